"""The two renderings of the claims (evoloco.findings.claims): `evoloco reproduce`'s page and
the section of a report's comparisons.md.

    document(runs, ...)      the page's generated block: data, the chapter's test, the setup,
                             the claims side by side for every run, replays, older versions
    comparisons_section(run) comparisons.md's last section: the same rows, one line each
    write(out, text)         the page into a file, between its BEGIN and END markers if it has them
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from evoloco import rundir, stats
from evoloco.findings import claims as cl
from evoloco.findings import statistics as st
from evoloco.findings.runs import BASE_ARCH, Replay, Run, replays
from evoloco.findings.setup import by_design_table, cell

BEGIN = "<!-- evoloco reproduce: begin -->"
END = "<!-- evoloco reproduce: end -->"
REPLAY_TOLERANCE = 0.1
WAITS = "waits for the 1000-generation run"


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cell(c) for c in cells) + " |"


def data_table(runs: Sequence[Run], sweep: Sequence[Run], older: Sequence[Run]) -> str:
    lines = [
        "| data | role | device | design | commit | algorithm version |",
        "|---|---|---|---|---|---|",
    ]
    entries = [(runs[0], "the run")] + [(r, "beside it") for r in runs[1:]]
    entries += [(r, "population sweep") for r in sweep] + [(r, "older version") for r in older]
    for r, role in entries:
        lines.append(
            _row((f"`{r.path}`", role, r.device, r.design(), r.version.commit, r.version.label()))
        )
    return "\n".join(lines) + "\n"


def chapter_tests(run: Run, f1: np.ndarray | None = None) -> list[st.Compared]:
    """Section 3.5.1's comparisons: every architecture against NNType0 on f1, per algorithm."""
    f1 = run.best_f1 if f1 is None else f1
    return st.compared(f1, run.algorithms, run.architectures, BASE_ARCH)


def chapter_table(run: Run) -> str:
    """Section 3.5.1's test, with Holm's correction over its tests and the chance count."""
    if BASE_ARCH not in run.architectures:
        return f"No {BASE_ARCH} in `{run.path}`: the chapter's test cannot be made.\n"
    n = len(run.seeds)
    lines = [
        f"| algorithm | architecture | {BASE_ARCH} f1 (m) | f1 (m) | difference, 95% CI (m) | "
        f"t vs {BASE_ARCH} | alpha 0.05 | alpha 0.01 | Holm, 0.05 | detectable (m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    tests = chapter_tests(run)
    held = st.holm([c.test.p for c in tests])
    for c, h in zip(tests, held, strict=True):
        d, test = c.diff, c.test
        cells = (
            c.group,
            c.other,
            st.mean_sd(c.x1, 4),
            st.mean_sd(c.x2, 4),
            f"{d.mean:+.4f} [{d.low:+.4f}, {d.high:+.4f}]" if d.n >= 2 else "n/a",
            test.text,
            "yes" if test.mark else "no",
            "yes" if test.mark == "**" else "no",
            "yes" if h else "no",
            f"{c.detectable:.4f}" if d.n >= 2 else "n/a",
        )
        lines.append("| " + " | ".join(cells) + " |")
    outcomes = []
    for alg in run.algorithms:
        parts = [f"{c.other} {st.chapter_outcome(c.test)}" for c in tests if c.group == alg]
        outcomes.append(f"- {alg}: " + "; ".join(parts) + ".")
    if n < 2:
        legend = f"N = {n}: no paired t-test (it needs at least 2 seeds), so no outcome above."
    else:
        legend = (
            f"N = {n}, df = {n - 1}: different at alpha 0.05 where |t| > "
            f"{stats.critical_value(n, st.ALPHA):.3f}, at 0.01 where |t| > "
            f"{stats.critical_value(n, st.ALPHA_STRICT):.3f} (two-tailed). t of equation 3.3 "
            f"with D = {BASE_ARCH} - architecture, bracketed where the architecture's mean is "
            "lower; the difference is architecture - NNType0 with its 95% confidence interval; "
            "Holm: significant after Holm's correction over the table's tests; detectable: the "
            f"smallest true difference the test at alpha 0.05 finds with power {st.POWER} "
            "(`stats.minimum_detectable_effect`). "
            + st.chance_line([c.test.p for c in tests], "tests")
        )
    caveat = st.few_df_line([n])
    return "\n".join(lines + ["", legend] + ([caveat] if caveat else []) + ["", *outcomes]) + "\n"


def verdict_text(row: cl.Row, verdict: st.Verdict | None = None) -> str:
    """The verdict cell: the word (bold), its reason, and the scale mark where the evidence is
    smaller than the thesis design."""
    verdict = row.result.verdict if verdict is None else verdict
    mark = f" ({row.scale}: {WAITS})" if row.scale else ""
    if row.scale.startswith("small sweep"):
        mark = f" ({row.scale})"
    return f"**{verdict.word}**{mark}" + (f": {verdict.reason}" if verdict.reason else "")


def tally(rows: Sequence[cl.Row]) -> str:
    """'1 agrees, 3 inconclusive, 2 n/a; 5 of them on a small run or sweep'."""
    counts = {k: sum(r.result.verdict.word == k for r in rows) for k in st.VERDICTS}
    text = ", ".join(f"{n} {k}" for k, n in counts.items() if n)
    small = sum(bool(r.scale) for r in rows if r.result.verdict.word != st.NA)
    return text + (
        f"; {small} of the verdicts on a run or sweep smaller than the thesis design"
        if small
        else ""
    )


def _keyed(rows: Sequence[cl.Row]) -> dict[str, cl.Row]:
    return {r.result.finding: r for r in rows}


def claims_table(runs: Sequence[Run], by_run: Sequence[list[cl.Row]]) -> str:
    """The claims, one row per finding, each run's measurement, verdict and Holm verdict side by
    side."""
    head = ["#", "finding", "claim (source) and test"]
    for r in runs:
        where = "" if len(runs) == 1 else f" (`{r.path}`)"
        head += [f"measured{where}", f"verdict{where}", f"Holm{where}"]
    lines = [_row(head), "|" + "---|" * len(head)]
    keyed = [_keyed(rows) for rows in by_run]
    holms = [
        dict(zip([r.result.finding for r in rows], cl.holm_verdicts(rows), strict=True))
        for rows in by_run
    ]
    findings = list(dict.fromkeys(r.result.finding for rows in by_run for r in rows))
    first: dict[str, int] = {}
    for i, finding in enumerate(findings, 1):
        claim = next(k[finding].claim for k in keyed if finding in k)
        text = (
            f"as row {first[claim.key]}" if claim.key in first else f"{claim.source} {claim.test}"
        )
        first.setdefault(claim.key, i)
        cells = [str(i), finding, text]
        for k, h in zip(keyed, holms, strict=True):
            if finding not in k:
                cells += ["not in this run", "-", "-"]
                continue
            row, holm = k[finding], h[finding]
            cells += [row.result.measured, verdict_text(row)]
            cells.append("- (not a direction test)" if holm is None else verdict_text(row, holm))
        lines.append(_row(cells))
    return "\n".join(lines) + "\n"


def sanity_lines(run: Run) -> list[str]:
    rows = cl.evaluate(run, (), cl.SANITY)
    return [
        f"- {r.result.finding} ({r.claim.source} {r.claim.test}): **{r.result.verdict.text}**; "
        f"{r.result.measured}."
        for r in rows
    ]


def family_line(rows: Sequence[cl.Row]) -> str:
    ps = [c.test.p for r in rows if r.result.direction for c in r.result.tests]
    sizes = [c.diff.n for r in rows for c in r.result.tests]
    line = (
        "Multiple comparisons: a direction claim agrees only where each of its architectures is "
        "significant, so the claim's own error stays at alpha; but the page makes many tests. "
        + st.chance_line(ps, "per-architecture tests of the direction claims")
        + " The Holm column judges each direction claim on the Holm-corrected tests."
    )
    caveat = st.few_df_line(sizes)
    return line + (f" {caveat}" if caveat else "")


def replay_markdown(run: Run, replay: Replay) -> str:
    """The share within REPLAY_TOLERANCE, the worst cases, and the chapter's test again on the
    replayed f1."""
    rows = replay.rows
    recorded = np.array([r["recorded"] for r in rows])
    again = np.array([r["replayed"] for r in rows])
    rel = (again - recorded) / np.maximum(np.abs(recorded), 1e-12)
    within = np.abs(rel) <= REPLAY_TOLERANCE
    worst = np.argsort(-np.abs(rel), kind="stable")[:5]
    lines = [
        f"`{replay.path}`: {len(rows)} best genomes replayed {replay.how}: within "
        f"{REPLAY_TOLERANCE:.0%} of the recorded f1 {within.mean():.1%} ({int(within.sum())} of "
        f"{len(rows)}); median |relative difference| {np.median(np.abs(rel)):.2g}; mean f1 "
        f"recorded {recorded.mean():.4f} m, replayed {again.mean():.4f} m.",
        "",
        "| algorithm | architecture | seed | recorded f1 (m) | replayed f1 (m) | difference |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {rows[i]['algorithm']} | {rows[i]['architecture']} | {rows[i]['seed']} | "
        f"{recorded[i]:.4f} | {again[i]:.4f} | {rel[i]:+.0%} |"
        for i in worst
    ]
    f1 = np.full(run.best_f1.shape, np.nan)
    for r in rows:
        a, t = run.index(r["algorithm"], r["architecture"])
        f1[a, t, run.seeds.index(r["seed"])] = r["replayed"]
    before, after = chapter_tests(run), chapter_tests(run, f1)
    changed = [
        f"{a.group} {a.other}: {st.chapter_outcome(a.test)} recorded, "
        f"{st.chapter_outcome(b.test)} replayed"
        for a, b in zip(before, after, strict=True)
        if st.chapter_outcome(a.test) != st.chapter_outcome(b.test)
    ]
    lines += [
        "",
        "The chapter's test on the replayed f1: "
        + ("; ".join(changed) if changed else "every outcome as on the recorded f1")
        + f" ({len(before)} tests).",
    ]
    return "\n".join(lines) + "\n"


def _design_sentence(run: Run) -> str:
    if run.is_thesis_design():
        return f"`{run.path}` is the thesis design."
    what = "a partial run" if run.partial else "not the thesis design"
    return (
        f"`{run.path}` is {what} ({run.design()}): verdicts on claims about the thesis design "
        f"are marked and {WAITS}."
    )


def document(
    runs: Sequence[Run],
    sweep: Sequence[Run] = (),
    older: Sequence[Run] = (),
    replay_c: Sequence[Replay] = (),
    command: str = "",
) -> str:
    """The generated block of the page: runs[0] is the run, the others are set beside it."""
    run = runs[0]
    by_run = [cl.evaluate(r, sweep) for r in runs]
    text = [
        f"Generated by `{command}`; do not edit by hand. "
        + " ".join(_design_sentence(r) for r in runs),
        "",
        "### Data",
        "",
        data_table(runs, sweep, older),
    ]
    for r in runs:
        text += [
            f"### The chapter's test (§3.5.1): each architecture against {BASE_ARCH} on f1",
            "",
            f"`{r.path}`:",
            "",
            chapter_table(r),
        ]
    text += ["### By design: where this setup departs from the thesis's", "", by_design_table(run)]
    text += ["### The claims, tested", ""]
    text += [
        f"Verdicts on `{r.path}`: {tally(rows)}." for r, rows in zip(runs, by_run, strict=True)
    ]
    text += ["", family_line(by_run[0]), "", claims_table(runs, by_run)]
    text += ["Sanity checks (they follow from the definitions; not counted as verdicts):", ""]
    for r in runs:
        text += sanity_lines(r)
    text += ["", "Claims not tested here:", "", *[f"- {line}" for line in cl.untested(run)], ""]
    for r in runs:
        for replay in replays(r, replay_c):
            text += ["### Replays of the best genomes", "", replay_markdown(r, replay)]
    for old in older:
        lacks = "; ".join(f"{c.commit}: {c.what}" for c in old.version.missing()) or "unknown"
        text += [
            f"### An older algorithm version: `{old.path}`",
            "",
            f"Commit {old.version.commit}, {old.version.label()}; it lacks {lacks}. Nothing "
            "above comes from it. The chapter's test on it:",
            "",
            chapter_table(old),
        ]
        text += [replay_markdown(old, replay) for replay in replays(old, replay_c)]
    return "\n".join(text)


def comparisons_section(run: Run) -> str:
    """comparisons.md's section: the claims' rows on this run, one line each (the full tests:
    `evoloco reproduce`)."""
    rows = cl.evaluate(run)
    lines = [
        "### The claims of the sources, checked on this run",
        "",
        "The rows of `evoloco reproduce`'s page (docs/reproduction.md gives each claim's source "
        "and test), computed by the same code: evoloco.findings.claims. The cost table above, "
        "evaluations to 90% of a run's own final best f1, is evoloco's metric and no claim.",
        "",
        f"Verdicts: {tally(rows)}. {family_line(rows)}",
        "",
    ]
    holm = cl.holm_verdicts(rows)
    for r, h in zip(rows, holm, strict=True):
        extra = "" if h is None or h == r.result.verdict else f"; with Holm: {h.text}"
        lines.append(f"- {r.result.finding}: {verdict_text(r)}{extra}.")
    lines += ["", *sanity_lines(run)]
    return "\n".join(lines) + "\n"


def write(out, text: str) -> None:
    """Replace the text between BEGIN and END in `out` if it has them, else write it whole."""
    old = out.read_text() if out.is_file() else ""
    if BEGIN in old and END in old:
        head, rest = old.split(BEGIN, 1)
        text = f"{head}{BEGIN}\n{text}\n{END}{rest.split(END, 1)[1]}"
    rundir.write_text(out, text)

"""Where a run's numbers come from: evoloco's commit (with the dirty check), and the algorithm
version that commit holds.

    commit(src)               "<full sha>" or "<full sha>-dirty"; None where git cannot tell
    algorithm_version(commit) Version: how many of ALGORITHM_CHANGES the commit contains

The dirty check counts changed tracked files anywhere in the checkout and untracked files in the
source that a run executes or reads (evoloco/ and configs/): a new module or config that git does
not know changes the numbers as much as an edited one. Untracked files elsewhere (run directories,
notebooks' outputs) do not. runner.versions records `commit` in every run's versions.json;
evoloco.findings places it with `algorithm_version`.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import NamedTuple

SOURCE = Path(__file__).resolve().parent.parent  # the checkout evoloco runs from
RUN_SOURCES = ("evoloco", "configs")  # where an untracked file makes a commit dirty


def _git(src: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["git", "-C", str(src), *args], capture_output=True, text=True, timeout=10
    )


def commit(src: Path = SOURCE) -> str | None:
    """HEAD of the checkout at `src`, "-dirty" appended where a tracked file is changed or an
    untracked one lies under RUN_SOURCES; None where git cannot tell (no git, not a checkout)."""
    try:
        head = _git(src, "rev-parse", "HEAD")
        tracked = _git(src, "status", "--porcelain", "--untracked-files=no")
        untracked = _git(src, "ls-files", "--others", "--exclude-standard", "--", *RUN_SOURCES)
    except (OSError, subprocess.SubprocessError):
        return None
    if any(p.returncode != 0 for p in (head, tracked, untracked)):
        return None
    dirty = tracked.stdout.strip() or untracked.stdout.strip()
    return head.stdout.strip() + ("-dirty" if dirty else "")


class Change(NamedTuple):
    """A change to evoloco's algorithms that changes a study's results."""

    commit: str
    what: str


ALGORITHM_CHANGES = (
    Change(
        "c8439be",
        "SPANN keeps its whole non-dominated set (before: thinned to population // 2 by PDE's "
        "neighbourhood rule) and PDE's children enter only if they dominate their main parent "
        "(before: every child entered)",
    ),
    Change(
        "8f12d25",
        "PDE's fixed rates hand-tuned on the quadruped, crossover 0.1 and mutation 0.01 "
        "(before: 0.3 and 0.01, tuned on ZDT1)",
    ),
    Change(
        "cdb0f5e",
        "self-adapted rates repaired into [0.01, 1] (`repair: floor`; before: clipped into "
        "[0, 1], where they die at 0)",
    ),
)


class Version(NamedTuple):
    """A run's algorithm version: its commit ("-dirty" kept) and how many ALGORITHM_CHANGES it
    holds (None: git cannot tell)."""

    commit: str
    changes: int | None

    def same(self, other: Version) -> bool:
        if self.changes is None or self.changes != other.changes:
            return False
        dirty = self.commit.endswith("-dirty") or other.commit.endswith("-dirty")
        return not dirty or self.commit == other.commit

    def missing(self) -> tuple[Change, ...]:
        return ALGORITHM_CHANGES[self.changes :] if self.changes is not None else ()

    def label(self) -> str:
        if self.changes is None:
            return f"unknown (git cannot place {self.commit})"
        dirty = ", with uncommitted changes" if self.commit.endswith("-dirty") else ""
        if self.changes == len(ALGORITHM_CHANGES):
            return f"current (since {ALGORITHM_CHANGES[-1].commit}{dirty})"
        return f"older (before {ALGORITHM_CHANGES[self.changes].commit}{dirty})"


def algorithm_version(commit: str | None, src: Path = SOURCE) -> Version:
    """The Version of `commit`, from `git merge-base --is-ancestor` in `src`."""
    commit = str(commit or "?")
    base = commit.removesuffix("-dirty")
    held = []
    for change in ALGORITHM_CHANGES:
        try:
            done = _git(src, "merge-base", "--is-ancestor", change.commit, base)
        except (OSError, subprocess.SubprocessError):
            return Version(commit, None)
        if done.returncode not in (0, 1):
            return Version(commit, None)
        held.append(done.returncode == 0)
    count = sum(held)
    ordered = held == [True] * count + [False] * (len(held) - count)
    return Version(commit, count if ordered else None)

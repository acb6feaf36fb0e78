"""Where a run's setup departs from the thesis's, or fills in what it leaves open: one row per
choice, with the thesis's words, the run's value (from its config) and where it is chosen.
"""

from __future__ import annotations

from evoloco.config import Config
from evoloco.findings.runs import Run


def cell(text: str) -> str:
    """Text made safe for one Markdown table cell."""
    return text.replace("|", "\\|").replace("\n", " ")


def _options(config: Config, name: str) -> str:
    given = (config.algorithms or {}).get(name)
    return f"this run: {given}" if given else "this run: the defaults"


def _seconds(config: Config) -> str:
    c = config.creature
    return f"{config.evolution.steps * c.timestep * c.substeps:g} s"


BY_DESIGN = (
    (
        "physics engine",
        "Vortex (CM Labs 2002), one creature at a time (§3.1)",
        lambda c: (
            f"MuJoCo, implementation {c.physics.impl} (c: plain C on the CPU; jax, "
            "warp: MJX), every creature of a study at once"
        ),
        "`physics.impl`; evoloco/creature.py builds the model",
    ),
    (
        "evaluation period",
        "'500 timesteps' (§3.4.1, Table 3.4); the length of a timestep is not given",
        lambda c: (
            f"{c.evolution.steps} control steps of {c.creature.substeps} physics steps of "
            f"{c.creature.timestep:g} s: {_seconds(c)} of simulated time"
        ),
        "`evolution.steps`, `creature.timestep`, `creature.substeps`",
    ),
    (
        "population, generations, repeats",
        "30, 1000, 10 (Table 3.4)",
        lambda c: f"{c.evolution.population}, {c.evolution.generations}, {len(c.study.seeds)}",
        "`evolution.population`, `evolution.generations`, `study.seeds`",
    ),
    (
        "maximum hidden units H",
        "not stated in chapter 3; 'a population size of 30 is approximately double the bound' "
        "H + 1 (§3.5) fits H = 15 (2 x 16 = 32)",
        lambda c: f"H = {c.evolution.num_hidden}",
        "`evolution.num_hidden`",
    ),
    (
        "genome",
        "Ω of (I + H) x (H + O) (§3.4), and 'a bias term' for the hidden and output units (§3.3.3)",
        lambda c: (
            f"Ω of (1 + I + H) x (H + O) = {1 + 12 + c.evolution.num_hidden} x "
            f"{c.evolution.num_hidden + 8}: row 0 is the bias"
        ),
        "evoloco/genome.py, evoloco/controllers.py",
    ),
    (
        "motors",
        "set 'the desired velocity', in [-5, +5] (Table 3.2); no torque limit given",
        lambda c: (
            f"velocity servos, gain {c.creature.servo_gain:g}, torque limit "
            f"{c.creature.torque_limit:g} N m, joint damping {c.creature.joint_damping:g}"
        ),
        "`creature.servo_gain`, `creature.torque_limit`, `creature.joint_damping`",
    ),
    (
        "contacts and solver",
        "not given",
        lambda c: (
            f"friction {c.creature.friction:g}, contact time constant "
            f"{c.creature.contact_timeconst:g} s, {c.creature.integrator} integrator, "
            f"{c.creature.solver} solver, {c.creature.iterations} iterations, "
            f"{c.creature.cone} friction cone"
        ),
        "`creature.friction`, `creature.contact_timeconst`, `creature.integrator`, "
        "`creature.solver`, `creature.iterations`, `creature.cone`",
    ),
    (
        "self-collision of the limbs",
        "not stated",
        lambda c: "on" if c.creature.self_collision else "off",
        "`creature.self_collision`",
    ),
    (
        "the algorithms' operators",
        "not spelt out in chapter 3 (the related papers: Abbass 2002, Teo & Abbass 2004)",
        lambda c: (
            "a child from three distinct survivors by the DE step; crossover per unit (a "
            "column of Ω with its switch); mutation N(0, eta) per gene"
        ),
        "SPEC section 4, evoloco/algorithms/de.py; `algorithms.<name>.mutation`",
    ),
    (
        "initial population",
        "not given",
        lambda c: "Ω ~ N(0, 1); each switch on with probability 0.5; delta, eta ~ U(0, 1)",
        "evoloco/genome.py (init_population)",
    ),
    (
        "SPANN's survivors",
        "'we only preserve the non-dominated set' (§3.5)",
        lambda c: (
            "the whole non-dominated set, filled up to 3 from the following fronts, "
            f"thinned only if it would fill the population ({_options(c, 'spann')})"
        ),
        "`algorithms.spann.min_survivors`, `algorithms.spann.max_survivors`",
    ),
    (
        "range of the self-adapted rates",
        "delta, eta in [0, 1] (Table 3.3)",
        lambda c: (
            "the DE step, then clipped into [0.01, 1] by default (`repair: floor`: at 0 a "
            "rate could never move again; docs/self_adaptation.md; "
            f"{_options(c, 'spann')} for SPANN)"
        ),
        "`algorithms.<name>.repair`",
    ),
    (
        "PDE's fixed rates",
        "'hand-tuned' (Teo & Abbass 2004)",
        lambda c: f"crossover 0.1, mutation 0.01, tuned on the quadruped ({_options(c, 'pde')})",
        "`algorithms.pde.crossover_rate`, `algorithms.pde.mutation_rate`; benchmarks/tune_pde.py",
    ),
    (
        "weighted sum's weights",
        "not given",
        lambda c: f"equal weights on the normalised objectives ({_options(c, 'weighted_sum')})",
        "`algorithms.weighted_sum.weights`",
    ),
    (
        "seeds",
        "'the same set of 10 seeds' in every experiment (§3.5.1), values not given",
        lambda c: f"seeds {', '.join(map(str, c.study.seeds))}",
        "`study.seeds`",
    ),
    (
        "evaluations of a genome",
        "one fitness per genotype (§3.4.1)",
        lambda c: f"{c.evolution.evaluations} a generation",
        "`evolution.evaluations`, `evolution.aggregate`",
    ),
    (
        "a simulation that fails",
        "not discussed",
        lambda c: "the worst f1, counted in the history (`failed`)",
        "evoloco/rollout.py",
    ),
)


def by_design_table(run: Run) -> str:
    """Every way the run's setup departs from the thesis's, or fills in what it leaves open."""
    lines = [
        f"| what | the thesis | `{run.path}` | where it is chosen |",
        "|---|---|---|---|",
    ]
    for what, thesis, ours, where in BY_DESIGN:
        cells = (what, thesis, ours(run.config), where)
        lines.append("| " + " | ".join(cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"

"""Config loading and validation (evoloco.config), in process."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

from evoloco import config as cfg
from evoloco import environ, yamlio
from evoloco.algorithms import ALGORITHMS
from evoloco.config import ConfigError, load_config, load_sweep
from evoloco.creature import QuadrupedSpec

REPO = Path(__file__).resolve().parent.parent


def test_thesis_config_is_table_3_4():
    """Thesis Table 3.4: population 30, 1000 generations, 500 timesteps, 10 repeats."""
    c = load_config("thesis")
    assert c.evolution.population == 30
    assert c.evolution.generations == 1000
    assert c.evolution.steps == 500
    assert c.evolution.num_hidden == 15
    assert c.study.seeds == tuple(range(10))
    assert c.study.architectures == ("NNType0", "NNType1", "NNType2", "NNType3")
    assert set(c.study.algorithms) == {"spann", "pde", "sde", "weighted_sum"}


def test_defaults_are_the_thesis_study():
    c = load_config(None)
    t = load_config("thesis")
    assert c.evolution == t.evolution and c.study == t.study and c.creature == t.creature


def test_quick_config_is_small():
    c = load_config("quick")
    work = (
        c.evolution.population
        * c.evolution.generations
        * c.evolution.steps
        * len(c.study.seeds)
        * len(c.study.architectures)
        * len(c.study.algorithms)
    )
    assert work <= 30 * 20 * 150 * 2 * 2, "quick must stay a few minutes on a CPU"
    assert c.study.algorithms == ("spann",)


def test_sweep_config_expands_to_large_populations():
    points = load_sweep("sweep_large")
    pops = [c.evolution.population for _, c in points]
    assert pops[0] == 30 and max(pops) >= 30_000 and pops == sorted(pops)
    assert [label for label, _ in points] == [f"population={p}" for p in pops]
    assert all(c.evolution.generations == points[0][1].evolution.generations for _, c in points)


def test_sweep_file_refused_by_load_config():
    with pytest.raises(ConfigError, match="sweep"):
        load_config("sweep_large")


def test_sweep_override_and_product():
    points = load_sweep(
        "sweep_large",
        ["sweep.evolution.population=[40,80]", "sweep.evolution.steps=[10,20,30]"],
    )
    assert len(points) == 6
    assert {(c.evolution.population, c.evolution.steps) for _, c in points} == {
        (p, s) for p in (40, 80) for s in (10, 20, 30)
    }
    assert points[0][0] == "population=40_steps=10"


def test_overrides_are_parsed_as_yaml():
    c = load_config(
        "quick",
        [
            "evolution.population=64",
            "study.seeds=[3, 5]",
            "study.architectures=[NNType1]",
            "run.name=my run",
            "run.video=false",
            "creature.friction=2",  # an int where a float is wanted
            "creature.torso_size=[0.05, 0.02, 0.01]",
            "algorithms.pde.crossover_rate=0.5",
        ],
    )
    assert c.evolution.population == 64
    assert c.study.seeds == (3, 5)
    assert c.study.architectures == ("NNType1",)
    assert c.run.name == "my run" and c.run.video is False
    assert c.creature.friction == 2.0 and isinstance(c.creature.friction, float)
    assert c.creature.torso_size == (0.05, 0.02, 0.01)
    assert c.algorithms == {"pde": {"crossover_rate": 0.5}}
    assert load_config("quick", ["run.name=null"]).run.name is None


def test_yaml_round_trip_and_hash(tmp_path):
    c = load_config("quick", ["evolution.population=12", "algorithms.pde.mutation_rate=0.2"])
    path = tmp_path / "c.yaml"
    path.write_text(cfg.to_yaml(c))
    back = load_config(path)
    assert back == c
    assert cfg.config_hash(back) == cfg.config_hash(c)
    # run.* never changes the results, so it is not part of the hash; everything else is
    assert cfg.config_hash(load_config(path, ["run.chunk=3"])) == cfg.config_hash(c)
    assert cfg.config_hash(load_config(path, ["evolution.steps=7"])) != cfg.config_hash(c)
    assert cfg.config_hash(load_config(path, ["creature.friction=0.5"])) != cfg.config_hash(c)


def test_experiment_hash_leaves_out_only_the_generations():
    c = load_config("quick")
    longer = load_config("quick", ["evolution.generations=99"])
    assert cfg.experiment_hash(longer) == cfg.experiment_hash(c)
    assert cfg.config_hash(longer) != cfg.config_hash(c)
    for other in ("evolution.steps=7", "evolution.population=12", "study.seeds=[4]"):
        assert cfg.experiment_hash(load_config("quick", [other])) != cfg.experiment_hash(c), other


# ----------------------------------------------------------------------------- evosax, --set


def test_set_an_evosax_strategy_option():
    """The strategy's name has a dot: algorithms.evosax.cma_es.std_init, not evosax -> cma_es."""
    pytest.importorskip("evosax")
    from evoloco import algorithms

    c = load_config(
        "quick",
        ["algorithms.evosax.cma_es.std_init=0.3", "study.algorithms=[spann,evosax.cma_es]"],
    )
    assert c.algorithms == {"evosax.cma_es": {"std_init": 0.3}}
    options = algorithms.lookup("evosax.cma_es").options(**c.algorithms["evosax.cma_es"])
    assert options.std_init == 0.3
    whole = load_config("quick", ["algorithms.evosax.pgpe={std_init: 0.2, learning_rate: 0.1}"])
    assert whole.algorithms == {"evosax.pgpe": {"std_init": 0.2, "learning_rate": 0.1}}
    (point,) = load_sweep("quick", ["sweep.algorithms.evosax.cma_es.std_init=[0.4]"])
    assert point[1].algorithms == {"evosax.cma_es": {"std_init": 0.4}}


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("algorithms.evosax.cmaes.std_init=0.3", ["algorithms.evosax.cmaes", "'evosax.cma_es'?"]),
        ("algorithms.evosax.cma_es.stdinit=0.3", ["algorithms.evosax.cma_es.stdinit", "std_init"]),
        ("algorithms.nsga3.x=1", ["algorithms.nsga3", "spann", "evosax.cma_es", "evosax.pgpe"]),
        ("study.algorithms=[evosax.pso2]", ["study.algorithms", "'evosax.pso'?", "evosax.snes"]),
        ("algorithms.evosax=1", ["algorithms.evosax.<strategy>.<option>"]),
        ("algorithms.evosax.cma_es.std_init.x=1", ["nested too deep"]),
    ],
)
def test_bad_evosax_keys_name_the_strategies(override, words):
    pytest.importorskip("evosax")
    with pytest.raises(ConfigError) as err:
        load_config("quick", [override])
    message = str(err.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


def test_without_evosax_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "evosax", None)  # `import evosax` fails as if not installed
    monkeypatch.delitem(sys.modules, "evoloco.algorithms.evosax_strategies", raising=False)
    for override, name in (("study.algorithms=[spam]", "spam"), ("algorithms.nsga3.x=1", "nsga3")):
        with pytest.raises(ConfigError) as err:
            load_config("quick", [override])
        message = str(err.value)
        assert f"unknown algorithm '{name}'" in message and "spann" in message, message
        assert "evosax.cma_es" not in message and "pip install -e '.[evosax]'" in message
        assert "evoloco[evosax]" in message, message
    with pytest.raises(ConfigError, match=r"needs evosax .*pip install -e '\.\[evosax\]'"):
        load_config("quick", ["study.algorithms=[evosax.cma_es]"])


# ----------------------------------------------------------------------------- base configs


def test_a_config_takes_what_it_does_not_name_from_its_base(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("base: quick\nevolution: {population: 12}\nrun: {name: mine}\n")
    got = load_config(path)
    # the same config built the other way: quick with the file's keys as overrides
    assert got == load_config("quick", ["evolution.population=12", "run.name=mine"])
    assert got.evolution.steps == load_config("quick").evolution.steps != 500  # not built-in
    note = cfg.base_note(path)
    assert note.startswith(f"{path} gives evolution.population, run.name; its base ")
    assert "quick.yaml gives creature, evolution.generations" in note and "study" in note
    # a base named by a path from the config's own folder, which has a base of its own
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "child.yaml").write_text("base: ../mine.yaml\nstudy: {seeds: [7]}\n")
    child = load_config(tmp_path / "sub" / "child.yaml")
    assert child == load_config("quick", ["evolution.population=12", "run.name=mine",
                                          "study.seeds=[7]"])  # fmt: skip
    assert cfg.base_note("quick") == ""


def test_bad_bases_are_refused_in_one_line(tmp_path):
    cases = {
        "loop_a.yaml": ("base: loop_b.yaml\n", ["loop_a.yaml", "cycle", "loop_b.yaml"]),
        "loop_b.yaml": ("base: loop_a.yaml\n", ["loop_b.yaml", "cycle"]),
        "missing.yaml": ("base: no_such_base\n", ["missing.yaml", "no_such_base", "not found"]),
        "number.yaml": ("base: 3\n", ["number.yaml", "base must be a config name"]),
        "typo.yaml": ("bse: quick\n", ["bse", "Did you mean 'base'"]),
    }
    for name, (text, _) in cases.items():
        (tmp_path / name).write_text(text)
    for name, (_, words) in cases.items():
        with pytest.raises(ConfigError) as err:
            load_config(tmp_path / name)
        message = str(err.value)
        assert "\n" not in message
        for word in words:
            assert word in message, message


def test_config_command_says_which_file_gave_what(tmp_path, capsys):
    from evoloco import cli

    path = tmp_path / "mine.yaml"
    path.write_text("base: quick\nevolution: {population: 12}\n")
    assert cli.main(["config", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"# {path} gives evolution.population; its base ")
    shown = yaml.safe_load(out)  # the full merged config
    assert shown == cfg.to_dict(load_config("quick", ["evolution.population=12"]))


def test_every_creature_field_is_settable():
    from evoloco.creature import QuadrupedSpec

    names = [f.name for f in dataclasses.fields(QuadrupedSpec)]
    dumped = yaml.safe_load(cfg.to_yaml(load_config("quick")))["creature"]
    assert sorted(dumped) == sorted(names)


def test_bare_name_is_found_from_another_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cfg.resolve_config_path("quick") == REPO / "configs" / "quick.yaml"
    assert cfg.resolve_config_path("quick.yaml") == REPO / "configs" / "quick.yaml"
    # a configs/ folder in the working directory comes first
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "quick.yaml").write_text("evolution: {population: 9}\n")
    assert load_config("quick").evolution.population == 9


BAD_OVERRIDES = [
    # (override, words the message must contain)
    ("evolution.popsize=3", ["evolution.popsize", "population"]),
    ("evolutoin.population=3", ["evolutoin", "evolution"]),
    ("creature.frction=1", ["creature.frction", "friction"]),
    ("run.chunks=1", ["run.chunks", "chunk"]),
    ("study.seed=[1]", ["study.seed", "seeds"]),
    ("algorithms.nsga3.x=1", ["algorithms.nsga3", "spann"]),
    ("algorithms.pde.crossover=0.3", ["algorithms.pde.crossover", "crossover_rate"]),
    ("evolution.population=abc", ["evolution.population", "integer"]),
    ("evolution.population=3.5", ["evolution.population", "integer"]),
    ("evolution.generations=true", ["evolution.generations", "integer"]),
    ("run.video=1", ["run.video", "true or false"]),
    ("creature.friction=slippery", ["creature.friction", "number"]),
    ("creature.torso_size=[0.04, 0.02]", ["creature.torso_size", "3"]),
    ("study.seeds=7", ["study.seeds", "list"]),
    ("algorithms.pde.crossover_rate=high", ["algorithms.pde.crossover_rate", "number"]),
    ("evolution.population=2", ["evolution.population", ">= 4"]),
    ("evolution.generations=0", ["evolution.generations", ">= 1"]),
    ("evolution.steps=-5", ["evolution.steps", ">= 1"]),
    ("evolution.num_hidden=0", ["evolution.num_hidden", ">= 1"]),
    ("creature.friction=-1", ["creature.friction", "> 0"]),
    ("creature.timestep=0", ["creature.timestep", "> 0"]),
    ("creature.integrator=leapfrog", ["creature.integrator", "implicitfast"]),
    ("study.seeds=[]", ["study.seeds", "non-empty"]),
    ("study.seeds=[1, 1]", ["study.seeds", "repeats"]),
    ("study.seeds=[-1]", ["study.seeds", "2^31"]),
    ("study.architectures=[NNType4]", ["study.architectures", "NNType4", "NNType3"]),
    ("study.algorithms=[spam]", ["study.algorithms", "spam", "spann"]),
    ("run.chunk=0", ["run.chunk", ">= 1"]),
    ("run.max_batch=0", ["run.max_batch", "null or an integer >= 1"]),
    ("run.checkpoint_every=-1", ["run.checkpoint_every", ">= 0"]),
    ("run.video_width=100", ["run.video_width", "multiple of 16"]),
    ("run.name=a/b", ["run.name", "/"]),
    ("algorithms.spann.min_survivors=2", ["algorithms.spann", "min_survivors"]),
    ("algorithms.spann.max_survivors=30", ["evolution.population=30", "max_survivors"]),
    ("evolution=3", ["evolution", "name a key"]),
    ("nonsense", ["nonsense", "section.key=value"]),
]


@pytest.mark.parametrize(("override", "words"), BAD_OVERRIDES, ids=[b[0] for b in BAD_OVERRIDES])
def test_bad_values_name_the_key(override, words):
    with pytest.raises(ConfigError) as err:
        load_config("quick", [override])
    message = str(err.value)
    for word in words:
        assert word in message, message
    assert "\n" not in message


def test_unknown_section_in_file(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("evolution: {population: 30}\nevolushun: {}\n")
    with pytest.raises(ConfigError, match="evolushun.*evolution"):
        load_config(path)


def test_section_must_be_a_mapping(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("evolution: [1, 2]\n")
    with pytest.raises(ConfigError, match="evolution: expected a mapping"):
        load_config(path)


def test_unreadable_files(tmp_path):
    with pytest.raises(ConfigError, match="not found.*nosuchconfig.*quick"):
        load_config("nosuchconfig")
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="directory"):
        load_config(tmp_path)
    bad = tmp_path / "bad.yaml"
    bad.write_text("evolution: {population: 30\nstudy: [\n")
    with pytest.raises(ConfigError, match=r"not valid YAML \(line"):
        load_config(bad)
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("just a string\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(scalar)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(ConfigError, match="binary.yaml"):
        load_config(binary)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode")
def test_unreadable_permissions(tmp_path):
    path = tmp_path / "secret.yaml"
    path.write_text("evolution: {}\n")
    path.chmod(0)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(path)


def test_empty_file_is_refused_and_braces_are_the_defaults(tmp_path):
    """An empty file is a mistake (a wrong path, a truncated copy), not the whole thesis study."""
    for text in ("", "# only a comment\n", "\n\n"):
        path = tmp_path / "empty.yaml"
        path.write_text(text)
        with pytest.raises(ConfigError, match=r"empty\.yaml' is empty: give at least one"):
            load_config(path)
    path.write_text("{}\n")
    assert load_config(path) == load_config(None)


def test_errors_in_a_file_name_the_file(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("evolution:\n  population: 2\n")
    with pytest.raises(ConfigError, match=r"mine\.yaml: evolution\.population must be"):
        load_config(path)
    # fixed by an override: fine; broken by an override: the message does not blame the file
    assert load_config(path, ["evolution.population=12"]).evolution.population == 12
    good = tmp_path / "good.yaml"
    good.write_text("evolution:\n  population: 12\n")
    with pytest.raises(ConfigError) as err:
        load_config(good, ["evolution.steps=0"])
    assert str(err.value).startswith("evolution.steps")


# ----------------------------------------------------------------------------- no bad value runs

QUADRUPED_FLOATS = [
    f.name
    for f in dataclasses.fields(QuadrupedSpec)
    if f.type in ("float", float) or "tuple[float" in str(f.type)
]


def test_every_float_of_the_creature_is_checked():
    assert len(QUADRUPED_FLOATS) >= 12 and "torso_size" in QUADRUPED_FLOATS


@pytest.mark.parametrize("name", QUADRUPED_FLOATS)
def test_nan_and_infinite_physics_are_refused(name):
    """NaN friction or an infinite timestep used to run to the end with every creature failed."""
    default = getattr(QuadrupedSpec(), name)
    for bad in (".nan", ".inf", "-.inf"):
        value = (
            f"[{', '.join([bad, *map(str, default[1:])])}]" if isinstance(default, tuple) else bad
        )
        with pytest.raises(ConfigError) as err:
            load_config("quick", [f"creature.{name}={value}"])
        message = str(err.value)
        assert message.startswith(f"creature.{name} must be") and "finite" in message, message


NEW_BAD_OVERRIDES = [
    # weights: one per objective (f1, f2); today a traceback once the run directory exists
    ("algorithms.weighted_sum.weights=[1, 2, 3]", ["algorithms.weighted_sum.weights", "2"]),
    ("algorithms.weighted_sum.weights=[1]", ["algorithms.weighted_sum.weights", "2"]),
    ("algorithms.weighted_sum.weights=[.nan, 1]", ["algorithms.weighted_sum.weights", "finite"]),
    # fixed rates are probabilities
    ("algorithms.pde.crossover_rate=1.5", ["algorithms.pde", "crossover_rate", "[0, 1]"]),
    ("algorithms.pde.mutation_rate=-0.1", ["algorithms.pde", "mutation_rate", "[0, 1]"]),
    ("algorithms.pde.crossover_rate=.nan", ["algorithms.pde.crossover_rate", "finite"]),
    ("algorithms.pde.mutation_rate=.inf", ["algorithms.pde.mutation_rate", "finite"]),
    # bounds: lower < upper, finite
    ("algorithms.spann.bounds=[1, 0]", ["algorithms.spann", "bounds", "lower < upper"]),
    ("algorithms.pde.bounds=[0.5, 0.5]", ["algorithms.pde", "bounds", "lower < upper"]),
    ("algorithms.sde.bounds=[0, .inf]", ["algorithms.sde.bounds", "finite"]),
    ("creature.joint_range=[1.0, 0.5]", ["creature.joint_range", "low < high"]),
    # options an algorithm ignores are not its options
    ("algorithms.spann.crossover_rate=0.5", ["algorithms.spann.crossover_rate", "repair"]),
    ("algorithms.sde.weights=[1, 1]", ["algorithms.sde.weights", "min_survivors"]),
    ("algorithms.pde.repair=reflect", ["algorithms.pde.repair", "crossover_rate"]),
    ("algorithms.pde.mutation=each", ["algorithms.pde.mutation", "'gene', 'unit'"]),
    # values the device cannot hold are refused on load, not with an OverflowError later
    ("evolution.population=99999999999", ["evolution.population", "2^31"]),
    ("evolution.population={a: 1, a: 2}", ["evolution.population", "duplicate key 'a'"]),
    # issue 31: integers MuJoCo and the device take as int32; weights that select nothing
    ("creature.substeps=2147483648", ["creature.substeps", "< 2^31"]),
    ("creature.iterations=4294967296", ["creature.iterations", "< 2^31"]),
    ("creature.ls_iterations=2147483648", ["creature.ls_iterations", "< 2^31"]),
    ("algorithms.weighted_sum.weights=[0, 0]", ["weighted_sum.weights", "at least one"]),
    ("algorithms.weighted_sum.weights=[-1, 2]", ["weighted_sum.weights", ">= 0"]),
    ('run.name="a\\0b"', ["run.name", "NUL"]),
    (f"run.name={'n' * 256}", ["run.name", "255 bytes"]),
]


@pytest.mark.parametrize(
    ("override", "words"), NEW_BAD_OVERRIDES, ids=[b[0] for b in NEW_BAD_OVERRIDES]
)
def test_bad_values_are_refused_on_load(override, words):
    # options of an algorithm are checked even when the study does not run it
    with pytest.raises(ConfigError) as err:
        load_config("quick", ["study.algorithms=[spann]", override])
    message = str(err.value)
    for word in words:
        assert word in message, message
    assert "\n" not in message


def test_duplicate_yaml_keys_are_refused(tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text("evolution:\n  population: 8\n  steps: 10\n  population: 80\n")
    with pytest.raises(
        ConfigError, match=r"twice\.yaml.*\(line 4, column 3\).*duplicate key 'population'"
    ):
        load_config(path)
    path.write_text("evolution: {population: 8}\nrun: {}\nevolution: {steps: 10}\n")
    with pytest.raises(ConfigError, match=r"line 3.*duplicate key 'evolution'"):
        load_config(path)


def test_algorithm_options_are_the_fields_of_their_options_record():
    """Every field of lookup(name).options is settable, and nothing else."""
    for name, entry in ALGORITHMS.items():
        fields = [f.name for f in dataclasses.fields(entry.options)]
        with pytest.raises(ConfigError) as err:
            load_config("quick", [f"algorithms.{name}.no_such_option=1"])
        assert str(err.value).endswith(f"Allowed in 'algorithms.{name}': {', '.join(fields)}")
        defaults = dataclasses.asdict(entry.options())
        overrides = [f"algorithms.{name}.{k}={json.dumps(v)}" for k, v in defaults.items()]
        c = load_config("quick", overrides)
        assert c.algorithms[name] == {k: defaults[k] for k in fields}
        assert entry.options(**c.algorithms[name]) == entry.options()


# ----------------------------------------------------------------------------- strict resume


def _digest(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))}


@pytest.fixture()
def stopped_run(tmp_path, monkeypatch):
    """A run directory as far as resuming reads it (its config.yaml)."""
    monkeypatch.setenv("EVOLOCO_COMPILE_CACHE", "0")
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(cfg.to_yaml(load_config("quick")))
    return run


RESUME_FLAGS = [
    # (flags, as the message shows them, the --set of the same key)
    (["--population", "16"], "--population 16", "evolution.population=16"),
    (["--steps", "7"], "--steps 7", "evolution.steps=7"),
    (["--arch", "NNType1", "NNType2"], "--arch NNType1 NNType2", "study.architectures=[NNType1]"),
    (["--seeds", "4", "5"], "--seeds 4 5", "study.seeds=[4,5]"),
    (["--algorithm", "pde"], "--algorithm pde", "study.algorithms=[pde]"),
]


@pytest.mark.parametrize(("flags", "shown", "same"), RESUME_FLAGS, ids=[r[1] for r in RESUME_FLAGS])
def test_resume_refuses_experiment_flags_like_set(stopped_run, capsys, flags, shown, same):
    """`--resume RUN --population 16` used to exit 0 and ignore the flag; --set was refused."""
    from evoloco import cli

    before = _digest(stopped_run)
    for argv, word in ((flags, shown), (["--set", same], same.partition("=")[0])):
        code = cli.main(["evolve", "--resume", str(stopped_run), *argv])
        err = capsys.readouterr().err
        assert code == 2, err
        (line,) = err.splitlines()
        assert line.startswith("evoloco: error: ") and "only run.* settings" in line, line
        assert word in line, line
    assert _digest(stopped_run) == before


@pytest.mark.parametrize("argv", [["--generations", "10"], ["--set", "evolution.generations=10"]])
def test_resume_may_extend_but_not_shorten_a_run(stopped_run, capsys, argv):
    """quick has 15 generations: a resume may raise them (tests/test_cli_runs.py runs one), not
    lower."""
    from evoloco import cli

    before = _digest(stopped_run)
    assert cli.main(["evolve", "--resume", str(stopped_run), *argv]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "evolution.generations = 10: a resumed run can only be extended" in line, line
    assert "evolution.generations = 15" in line, line
    assert _digest(stopped_run) == before


@pytest.mark.parametrize(
    "argv", [["--name", "other"], ["--out-dir", "elsewhere"], ["--set", "run.name=other"]]
)
def test_resume_refuses_a_new_place(stopped_run, capsys, argv):
    from evoloco import cli

    before = _digest(stopped_run)
    assert cli.main(["evolve", "--resume", str(stopped_run), *argv]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert f"a resumed run stays in {stopped_run}" in line and argv[1] in line, line
    assert _digest(stopped_run) == before


# ----------------------------------------------------------------------------- packaged configs


@pytest.mark.slow  # builds a wheel
def test_configs_ship_inside_the_package(tmp_path):
    """A non-editable install finds "quick" without a checkout (evoloco/configs/ in the wheel)."""
    src = tmp_path / "src"
    shutil.copytree(REPO / "evoloco", src / "evoloco", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "configs", src / "configs")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = tmp_path.glob("evoloco-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    shipped = sorted(p.name for p in (site / "evoloco" / "configs").glob("*.yaml"))
    assert shipped == sorted(p.name for p in (REPO / "configs").glob("*.yaml"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = "from evoloco import config; print(config.resolve_config_path('quick'))"
    out = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=elsewhere,
        env={**os.environ, "PYTHONPATH": str(site)},
    )
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == site / "evoloco" / "configs" / "quick.yaml"


def test_yaml_1_2_floats_are_numbers_and_round_trip():
    config = load_config("quick", ["creature.servo_gain=3e-4", "creature.tolerance=1E-9"])
    assert (config.creature.servo_gain, config.creature.tolerance) == (3e-4, 1e-9)
    with pytest.raises(ConfigError, match="run.name: expected null or a string, got 0.0002"):
        load_config("quick", ["run.name=2e-4"])  # unquoted, a number
    named = load_config("quick", ['run.name="2e-4"'])
    assert cfg.from_dict(yaml.load(cfg.to_yaml(named), yamlio.Loader)) == named


def test_a_null_section_takes_its_base_values(tmp_path):
    (tmp_path / "base.yaml").write_text("evolution: {population: 8, generations: 3}\n")
    (tmp_path / "mine.yaml").write_text("base: base.yaml\nevolution:\n  # to do\nstudy:\n")
    config = load_config(tmp_path / "mine.yaml")
    assert (config.evolution.population, config.evolution.generations) == (8, 3)
    assert config.study == cfg.StudyConfig()
    assert cfg.base_note(tmp_path / "mine.yaml").startswith(
        f"{tmp_path / 'mine.yaml'} gives nothing more; its base {tmp_path / 'base.yaml'} gives "
        "evolution;"
    )


@pytest.mark.parametrize(
    ("sweep", "label"),
    [("evolution.population: [8, 8]", "population=8"), ("creature.friction: [0.5, 0.50]", "0.5")],
)
def test_sweep_points_with_one_label_are_refused(tmp_path, sweep, label):
    (tmp_path / "s.yaml").write_text(f"sweep:\n  {sweep}\n")
    with pytest.raises(ConfigError, match=f"same label '.*{label}'"):
        cfg.load_sweep(tmp_path / "s.yaml")


def test_environment_is_validated_in_one_place():
    env = environ.environment({"EVOLOCO_C_THREADS": "3", "EVOLOCO_MEMORY_LIMIT": "1.5G"})
    assert (env.EVOLOCO_C_THREADS, env.EVOLOCO_MEMORY_LIMIT) == (3, 3 * 2**29)
    assert environ.environment({}) == environ.Environment()
    for name, bad in [("EVOLOCO_C_THREADS", x) for x in ("0", "-1", "two", " 3", "1.5")] + [
        ("EVOLOCO_MEMORY_LIMIT", x) for x in ("inf", "-5G", "lots", "0")
    ]:
        with pytest.raises(ConfigError, match=f"^{name} must be .* got {bad!r}$"):
            environ.environment({name: bad})

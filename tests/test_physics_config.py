"""The `physics:` config section (issue 38): its keys, the older creature.impl and
creature.deterministic that still load, the hashes that older runs' checkpoints hold, and a run
that enters evoloco.physics once, by physics.prepare."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from evoloco import config as cfg
from evoloco import physics, rundir, runner

GOLDEN = Path(__file__).resolve().parent / "golden" / "thesis_tiny_stopped"


@pytest.fixture(autouse=True)
def notices_again():
    cfg.notice.cache_clear()  # each test sees the notices its loads print
    yield
    cfg.notice.cache_clear()


def old_hash(data: dict) -> str:
    """experiment_hash as evoloco computed it before issue 38, from plain config data whose
    creature holds impl and deterministic: sha256 of the sorted JSON of all but run and
    evolution.generations (written out here, not taken from evoloco.config)."""
    d = {k: v for k, v in data.items() if k not in ("run", "physics")}
    d["evolution"] = {k: v for k, v in d["evolution"].items() if k != "generations"}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def test_the_physics_section_is_read_and_checked(caplog):
    c = cfg.load_config("quick", ["physics.impl=jax", "physics.deterministic=all"])
    assert c.physics == physics.Settings(impl="jax", deterministic="all")
    assert "impl" not in cfg.to_dict(c)["creature"]
    assert cfg.to_dict(c)["physics"] == {"impl": "jax", "deterministic": "all", "threads": None}
    assert caplog.messages == []  # nothing old: no notice
    for override, words in [
        ("physics.impl=cuda", "physics.impl must be one of ('auto', 'c', 'jax', 'warp'"),
        ("physics.deterministic=fast", "physics.deterministic must be one of"),
        ("physics.threads=0", "physics.threads must be null or an integer in [1, 2^31)"),
        ("physics.thread=2", "unknown key 'physics.thread'. Did you mean 'threads'?"),
    ]:
        with pytest.raises(cfg.ConfigError) as err:
            cfg.load_config("quick", [override])
        assert words in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_old_keys_load_with_a_notice_naming_the_new_one(tmp_path, caplog):
    old = tmp_path / "old.yaml"
    old.write_text("base: quick\ncreature:\n  impl: jax\n  deterministic: all\n  friction: 0.5\n")
    c = cfg.load_config(old)
    assert (c.physics.impl, c.physics.deterministic, c.creature.friction) == ("jax", "all", 0.5)
    assert caplog.messages == [  # warnings of the evoloco logger: the command prints them
        "creature.impl is now physics.impl: read as physics.impl=jax",
        "creature.deterministic is now physics.deterministic: read as physics.deterministic=all",
    ]
    # the same study under its new keys: the same config, the same hashes
    new = cfg.load_config("quick", ["physics.impl=jax", "physics.deterministic=all",
                                    "creature.friction=0.5"])  # fmt: skip
    assert new == c and cfg.experiment_hash(new) == cfg.experiment_hash(c)
    # an override in the old name too, and a sweep over it
    assert cfg.load_config("quick", ["creature.impl=c"]).physics.impl == "c"
    swept = old.with_name("sweep.yaml")
    swept.write_text("base: quick\nsweep:\n  creature.impl: [c, jax]\n")
    assert [(lb, p.physics.impl) for lb, p in cfg.load_sweep(swept)] == [
        ("impl=c", "c"), ("impl=jax", "jax")
    ]  # fmt: skip
    with pytest.raises(cfg.ConfigError, match=r"creature.impl is the old name of physics.impl"):
        cfg.load_config(old, ["physics.impl=c"])
    assert cfg.load_config(old, ["physics.impl=jax"]).physics.impl == "jax"  # they agree


def test_the_hash_of_a_config_is_the_one_written_before_the_physics_section():
    c = cfg.load_config("thesis", ["physics.impl=c", "evolution.generations=3"])
    old = cfg.to_dict(c)
    old["creature"].update(impl="c", deterministic="none")  # where runs before issue 38 had them
    assert cfg.experiment_hash(c) == old_hash(old)
    # physics.threads changes no bit: not hashed; impl and deterministic are
    assert cfg.experiment_hash(cfg.replace(c, physics={"threads": 3})) == cfg.experiment_hash(c)
    for change in ({"impl": "jax"}, {"deterministic": "all"}):
        assert cfg.experiment_hash(cfg.replace(c, physics=change)) != cfg.experiment_hash(c)


@pytest.fixture
def golden(tmp_path) -> Path:
    """A copy of the committed golden fixture: a run stopped by the code before issue 38, its
    config.yaml naming creature.impl and creature.deterministic."""
    if not GOLDEN.is_dir():
        pytest.skip("tests/golden/thesis_tiny_stopped is not in this tree")
    return Path(shutil.copytree(GOLDEN, tmp_path / "run"))


def test_a_committed_run_from_before_the_section_still_matches_its_checkpoint(golden, caplog):
    recorded = yaml.safe_load((golden / rundir.CONFIG).read_text())
    assert "impl" in recorded["creature"] and "physics" not in recorded  # the old layout
    with np.load(golden / rundir.CHECKPOINT) as z:
        stored = json.loads(str(z["meta"]))["experiment_hash"]
    assert old_hash(recorded) == stored  # the reference reads the run as its code did
    config = rundir.load_run_config(golden)
    assert config.physics.impl == recorded["creature"]["impl"]
    assert "creature.impl is now physics.impl: read as physics.impl=c" in caplog.messages
    assert cfg.experiment_hash(config) == stored
    rundir.verify_setup(golden, config)  # report, render and resume take it
    # a resume may set physics.threads (no bit changes), not the backend
    threads = rundir.load_run_config(golden, ["physics.threads=1"])
    assert threads.physics.threads == 1 and cfg.experiment_hash(threads) == stored
    with pytest.raises(cfg.ConfigError, match="only run.* settings and physics.threads may"):
        rundir.load_run_config(golden, ["physics.impl=jax"])


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [("impl: c", "impl: jax", "physics.impl"), ("deterministic: none", "deterministic: all",
                                                 "physics.deterministic")],
)  # fmt: skip
def test_a_real_change_to_an_old_run_is_still_refused(golden, old, new, key):
    path = golden / rundir.CONFIG
    text = path.read_text()
    assert text.count(f"  {old}\n") == 1
    path.write_text(text.replace(f"  {old}\n", f"  {new}\n"))
    with pytest.raises(rundir.RunDirError, match=rf"changed after the run .*: {key} is"):
        rundir.load_run_config(golden)  # report, render and resume load it so (verify_setup)
    config = cfg.load_config(path)
    with pytest.raises(rundir.RunDirError, match="written for a different config"):
        rundir.load_checkpoint(golden / rundir.CHECKPOINT, None, config)


def tiny(tmp_path: Path, *more: str) -> cfg.Config:
    sets = [
        "physics.impl=c", "evolution.population=4", "evolution.generations=1",
        "evolution.steps=5", "study.seeds=[0]", "study.architectures=[NNType0]", "run.chunk=1",
        "run.video=false", "run.plots=false", "run.progress=false", f"run.out_dir={tmp_path}",
        "run.name=walk", *more,
    ]  # fmt: skip
    return cfg.load_config("quick", sets)


def test_a_run_enters_the_physics_once(tmp_path, monkeypatch):
    # every public callable of evoloco.physics counted: a run (and its resume) calls prepare
    # once, and nothing else of the physics from outside it
    calls = []
    for name in physics.__all__:
        value = getattr(physics, name)
        if callable(value) and not isinstance(value, type) and not hasattr(value, "BACKEND"):

            def counted(*args, _name=name, _f=value, **kwargs):
                calls.append(_name)
                return _f(*args, **kwargs)

            monkeypatch.setattr(physics, name, counted)
    run_dir = runner.run(tiny(tmp_path))
    assert calls == ["prepare"]
    calls.clear()
    resumed = rundir.load_run_config(run_dir, ["evolution.generations=2"])
    runner.run(resumed, run_dir, resume=True)
    assert calls == ["prepare"]
    assert rundir.load_results(run_dir).history["generation"].tolist() == [1, 2]

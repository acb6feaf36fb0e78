"""Bad input and faults of issue 41 that need no subprocess, in process: config files and values
past their bounds, numbers read as the user meant, a run's own files trusted no further than its
folder, its setup verified, memory and output faults worded by their cause. Each case ends in one
line (a ConfigError, RunDirError, RenderError or OSError, as the command prints it) or is made
right; tests/test_faults.py has the cases that need the `evoloco` command itself."""

import errno
import json
import os
import re
import resource
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from evoloco import cli, commands, environ, memory, render, rundir, runner, yamlio
from evoloco import config as cfg
from evoloco.config import ConfigError

# imageio starts ffmpeg with fork+exec, which JAX (imported here) warns about needlessly
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
REPO = Path(__file__).resolve().parent.parent
TINY = ["evolution.population=8", "evolution.steps=10", "study.seeds=[0]"]


def refused(match: str, fn, *args, error=ConfigError, **kw) -> str:
    """The one line of the error `fn(*args)` raises (asserted to hold `match`, a regex)."""
    with pytest.raises(error) as info:
        fn(*args, **kw)
    line = str(info.value) if error is not OSError else commands.os_error_line(info.value)
    assert "\n" not in line and re.search(match, line), line
    return line


# ----------------------------------------------------------------------------- 3: bounds


def test_a_config_file_larger_than_the_bound_is_refused_without_reading_on(tmp_path):
    start = time.monotonic()
    refused(r"'/dev/zero' is larger than 1 MiB", cfg.load_config, "/dev/zero")
    assert time.monotonic() - start < 5
    big = tmp_path / "big.yaml"
    big.write_text("evolution: {population: 8}\n" + "# padding\n" * (yamlio.MAX_FILE_BYTES // 10))
    refused("larger than 1 MiB", cfg.load_config, big)


def test_an_alias_bomb_is_refused_at_once(tmp_path):
    # nine levels of nine aliases: 9^9 = 387 million strings expanded, a few hundred bytes of text
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    (tmp_path / "bomb.yaml").write_text("\n".join(lines) + "\n")
    start = time.monotonic()
    line = refused("alias", cfg.load_config, tmp_path / "bomb.yaml")
    assert time.monotonic() - start < 5 and "fewer creatures" not in line
    (tmp_path / "self.yaml").write_text("evolution: &e [*e]\n")
    refused("refers to the value that holds it", cfg.load_config, tmp_path / "self.yaml")


@pytest.mark.parametrize("where", ["file", "set"])
def test_nesting_3000_deep_is_one_line(tmp_path, where):
    deep = "[" * 3000 + "]" * 3000
    if where == "file":
        (tmp_path / "deep.yaml").write_text(f"evolution: {{population: {deep}}}\n")
        refused(
            r"deep.yaml' is refused .*nested deeper than 32",
            cfg.load_config,
            tmp_path / "deep.yaml",
        )
    else:
        line = refused(
            "nested deeper than 32", cfg.load_config, "quick", [f"evolution.population={deep}"]
        )
        assert len(line) < 300, line
    # aliases nest too: 20 levels of a list holding the previous one, twice
    text = "a0: &a0 [[[[1]]]]\n" + "".join(f"a{i}: &a{i} [[*a{i - 1}]]\n" for i in range(1, 20))
    (tmp_path / "alias_deep.yaml").write_text(text)
    refused("aliases expanded", cfg.load_config, tmp_path / "alias_deep.yaml")


def test_a_complex_key_is_one_line(tmp_path):
    (tmp_path / "key.yaml").write_text("? [a, b]\n: 1\n")
    refused(
        r"line 1, column 3\): a key must be a plain name, not a list",
        cfg.load_config,
        tmp_path / "key.yaml",
    )
    refused(
        "a key must be a plain name, not a mapping",
        cfg.load_config,
        "quick",
        ["run.name={? {a: 1}: 2}"],
    )


# ----------------------------------------------------------------------------- 7: values


def _yaml_1_1(text: str):
    """The loader as it was (PyYAML's YAML 1.1 SafeLoader with the 1.2 floats): the reference
    for what every committed config must still read as."""

    class Old(yaml.SafeLoader):
        pass

    Old.add_implicit_resolver("tag:yaml.org,2002:float", yamlio.FLOAT_1_2, list("-+0123456789."))
    return yaml.load(text, Loader=Old)


@pytest.mark.parametrize(
    ("text", "value"),
    [("017", 17), ("0017", 17), ("-017", -17), ("+8", 8), ("1_000", 1000), ("0o17", 15),
     ("0x1F", 31), ("0", 0), ("1:30", "1:30"), ("2e-4", 2e-4), ("'017'", "017")],
)  # fmt: skip
def test_integers_are_yaml_1_2(text, value):
    # 7a: 017 was YAML 1.1's octal 15, 1:30 its sexagesimal 90; int(text, 10) is what was meant
    got = yamlio.load(f"a: {text}")["a"]
    assert got == value and type(got) is type(value)
    assert yaml.load(yaml.dump({"a": got}, Dumper=yamlio.Dumper), Loader=yamlio.Loader) == {
        "a": got
    }


def test_population_017_is_17():
    assert cfg.load_config("quick", ["evolution.population=017"]).evolution.population == 17
    assert _yaml_1_1("a: 017")["a"] == 15  # what it was


def committed_configs() -> list[Path]:
    found = sorted((REPO / "configs").glob("*.yaml"))
    found += sorted(p for p in (REPO / "docs").rglob("config.yaml"))
    found += sorted(p for p in (REPO / "benchmarks" / "results").rglob("config.yaml"))
    found += sorted(p for p in (REPO / "tests").rglob("config.yaml"))
    return found


@pytest.mark.parametrize("path", committed_configs(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_committed_config_reads_as_it_did(path):
    # the YAML changes (1.2 integers, bounds) leave every committed file's values as they were
    text = path.read_text()
    assert cfg._plain_yaml(yamlio.load(text)) == cfg._plain_yaml(_yaml_1_1(text))
    if path.parent.name != "configs" or "sweep" not in text:
        cfg.load_sweep(path)  # validates, bounds included


@pytest.mark.parametrize(
    "override",
    ["creature.max_speed=1e308", "algorithms.evosax.cma_es.std_init=1e308",
     "algorithms.weighted_sum.weights=[1e308, 1]", "creature.friction=1e-300",
     "creature.timestep=3.5e38"],
)  # fmt: skip
def test_values_are_checked_in_float32(override):
    # 7b: float64 holds 1e308; the device's float32 makes it inf (and 1e-300 zero)
    key, _, text = override.partition("=")
    number = float(re.sub(r"[\[\],]|\s1$", "", text).split()[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        as32 = np.float32(number)
    assert not np.isfinite(as32) or as32 == 0  # numpy's word for it: the reference
    extra = ["study.algorithms=[weighted_sum]"] if "weighted_sum" in key else []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no raw RuntimeWarning either
        refused(
            rf"^{re.escape(key)} must be a number float32 holds",
            cfg.load_config,
            "quick",
            [override, *extra],
        )


def test_values_float32_holds_are_accepted():
    c = cfg.load_config("quick", ["creature.max_speed=3.0e38", "creature.armature=1.5e-45"])
    assert np.isfinite(np.float32(c.creature.max_speed)) and np.float32(c.creature.armature) > 0


def test_an_empty_section_without_a_base_is_refused(tmp_path):
    # 7c: `evolution:` alone read as "the built-in defaults": the thesis-size study
    (tmp_path / "c.yaml").write_text("evolution:\n  # to fill in\n")
    refused(
        r"section 'evolution' is empty .* no base .* `evolution: \{\}`",
        cfg.load_config,
        tmp_path / "c.yaml",
    )
    (tmp_path / "d.yaml").write_text("evolution: {}\n")
    assert cfg.load_config(tmp_path / "d.yaml") == cfg.load_config(None)


def test_a_newline_or_control_character_in_a_name_is_refused():
    # 7h: a newline in --name split the log lines
    refused(
        r"run.name must be .* \(it has a newline\)", cfg.load_config, "quick", ['run.name="a\\nb"']
    )
    refused(
        r"run.out_dir must be .* \(it has '\\x1b'\)",
        cfg.load_config,
        "quick",
        ['run.out_dir="a\\eb"'],
    )


def test_a_tilde_in_out_dir_is_the_home_folder(tmp_path, monkeypatch):
    # 7g: --set run.out_dir=~/x made a folder named ~
    monkeypatch.setenv("HOME", str(tmp_path))
    config = cfg.load_config("quick", ["run.out_dir=~/x", "run.name=r"])
    assert rundir.new_run_dir(config) == Path(os.path.expanduser("~/x")) / "r"
    rundir.check_writable(rundir.new_run_dir(config))
    monkeypatch.chdir(tmp_path)
    made = rundir.create(config, {})
    assert made == tmp_path / "x" / "r" and not (tmp_path / "~").exists()


def test_environment_variables_are_checked(monkeypatch, tmp_path):
    # 7f, 8b: EVOLOCO_COMPILE_CACHE=banana was taken; MUJOCO_GL=bogus was blamed on OpenGL
    refused(
        r"EVOLOCO_COMPILE_CACHE must be 1 .* or 0 .* got 'banana'",
        environ.environment,
        {"EVOLOCO_COMPILE_CACHE": "banana"},
    )
    refused(
        r"MUJOCO_GL must be one of egl, osmesa, glfw .* got 'bogus'",
        environ.environment,
        {"MUJOCO_GL": "bogus"},
    )
    refused(
        "got 'bogus'", environ.environment, {"EVOLOCO_MUJOCO_GL": "bogus", "MUJOCO_GL": "disable"}
    )
    assert environ.gl_backend({"EVOLOCO_MUJOCO_GL": "OSMesa"}) == "osmesa"
    assert environ.gl_backend({"MUJOCO_GL": "disable"}) == ""
    # 7f: an empty EVOLOCO_CACHE_DIR is unset (it made ./jax)
    for name in ("JAX_COMPILATION_CACHE_DIR", "WARP_CACHE_PATH", "EVOLOCO_COMPILE_CACHE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("EVOLOCO_CACHE_DIR", "")
    monkeypatch.setenv("HOME", str(tmp_path))
    cli._persistent_compile_cache()
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / ".cache" / "evoloco" / "jax")


# ----------------------------------------------------------------------------- 8: the cause


def test_a_bad_set_value_is_not_blamed_on_the_file(tmp_path):
    # 8c: quick.yaml has population 30, which equals 30.0 in Python
    line = refused(
        "evolution.population: expected an integer",
        cfg.load_config,
        "quick",
        ["evolution.population=30.0"],
    )
    assert "quick.yaml" not in line
    line = refused(
        "sweep point population=2.5",
        cfg.load_sweep,
        "quick",
        ["sweep.evolution.population=[8, 2.5]"],
    )
    assert "quick.yaml" not in line
    (tmp_path / "s.yaml").write_text("base: quick\nsweep: {evolution.population: [8, 2.5]}\n")
    refused(r"s.yaml: sweep point population=2.5", cfg.load_sweep, tmp_path / "s.yaml")


@pytest.mark.parametrize(
    ("override", "meant"),
    [("study.architectures=[nntype0]", "NNType0"), ("study.architectures=[NNTYPE3]", "NNType3"),
     ("study.algorithms=[evosax.CMA_ES]", "evosax.cma_es"), ("study.algorithms=[SPANN]", "spann"),
     ("algorithms.PDE.crossover_rate=0.5", "pde")],
)  # fmt: skip
def test_suggestions_ignore_case(override, meant):
    refused(f"Did you mean '{re.escape(meant)}'", cfg.load_config, "quick", [override])


def test_a_long_set_is_not_echoed_whole():
    # 8f: a 100 KB --set was printed whole
    for text in [
        "x" * 100_000 + "=1",
        "evolution.population=" + "9" * 100_000,
        "=" + "y" * 100_000,
    ]:
        line = refused(".", cfg.load_config, "quick", [text])
        assert len(line) < 400, len(line)


def test_memory_messages_name_the_cause(monkeypatch):
    # 8e: EVOLOCO_MEMORY_LIMIT=10 said "needs 0.0 MiB, 0.0 MiB allowed"
    monkeypatch.setenv("EVOLOCO_MEMORY_LIMIT", "10")
    config = cfg.load_config("quick", TINY)
    need = memory.genome_bytes(config)
    line = refused(
        "allowed by EVOLOCO_MEMORY_LIMIT",
        memory.check_memory,
        {},
        config,
        None,
        before=True,
        error=runner.RunError,
    )
    assert "0.0 MiB" not in line and "10 bytes" in line and f"{need / 2**10:.1f} KiB" in line
    assert "raise EVOLOCO_MEMORY_LIMIT" in line
    # 6b: num_hidden 2^31-1 was blamed on the population
    monkeypatch.setenv("EVOLOCO_MEMORY_LIMIT", "1G")
    huge = cfg.load_config("quick", [*TINY, f"evolution.num_hidden={2**31 - 1}"])
    line = refused(
        "evolution.num_hidden",
        memory.check_memory,
        {},
        huge,
        None,
        before=True,
        error=runner.RunError,
    )
    assert "fewer hidden units" in line and "population" not in line


def test_the_memory_check_sees_the_address_space_limit(monkeypatch):
    # 6a: ulimit -v 4000000 passed the check, then XLA ran out of memory
    with open("/proc/self/status") as f:
        size = next(int(ln.split()[1]) * 1024 for ln in f if ln.startswith("VmSize:"))
    limit = size + 300 * 2**20  # 300 MiB more than this process maps now
    real = resource.getrlimit
    monkeypatch.setattr(
        resource, "getrlimit", lambda r: (limit, limit) if r == resource.RLIMIT_AS else real(r)
    )
    free = memory._host_available()
    assert free <= 300 * 2**20 and free > 200 * 2**20, free  # less what was mapped meanwhile
    monkeypatch.delenv("EVOLOCO_MEMORY_LIMIT", raising=False)
    big = cfg.load_config("quick", [*TINY, "evolution.population=200000"])  # 1 GiB of genomes
    refused(
        "available on the host",
        memory.check_memory,
        {},
        big,
        None,
        before=True,
        error=runner.RunError,
    )


def test_device_memory_faults_are_one_line_and_leave_no_half_made_directory(tmp_path):
    # 6a: RESOURCE_EXHAUSTED was a traceback, and the new run's directory stayed
    err = RuntimeError(
        "RESOURCE_EXHAUSTED: Out of memory allocating 81920000000 bytes.\n" + "x\n" * 50
    )
    line = commands._device_memory(err)
    assert "\n" not in line and "RESOURCE_EXHAUSTED" in line and "run.max_batch" in line
    assert commands._device_memory(RuntimeError("another fault")) is None
    made = rundir.create(cfg.load_config("quick", ["run.name=r", f"run.out_dir={tmp_path}"]), {})
    assert sorted(p.name for p in made.iterdir()) == sorted(rundir.MADE)
    rundir.discard_new(made)
    assert list(tmp_path.iterdir()) == []
    kept = rundir.create(cfg.load_config("quick", ["run.name=k", f"run.out_dir={tmp_path}"]), {})
    (kept / rundir.CHECKPOINT).write_bytes(b"a checkpoint")
    rundir.discard_new(kept)
    assert (kept / rundir.CHECKPOINT).is_file()


@pytest.mark.parametrize("kind", ["dangling", "loop", "proc"])
def test_an_out_dir_that_cannot_be_made_is_found_before_compiling(tmp_path, kind):
    # 8a: found only after compiling, as "a file stands where a folder must be"
    where = {
        "dangling": tmp_path / "link",
        "loop": tmp_path / "a" / "x",
        "proc": Path("/proc/self/x"),
    }[kind]
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    line = refused(".", rundir.check_writable, where, error=OSError)
    words = {
        "dangling": "a symbolic link to",
        "loop": "ELOOP",
        "proc": "nothing can be written in it",
    }
    assert words[kind] in line and "a file stands" not in line and "--out-dir" in line, line


def test_report_and_render_faults_name_their_own_fix():
    # 8j: a report suggested an --out-dir it does not have
    for code in (errno.EROFS, errno.ENOSPC, errno.EACCES, errno.ENOTDIR):
        err = OSError(code, os.strerror(code), "runs/x/summary.md")
        assert "--out-dir" in commands.os_error_line(err, "evolve")
        for command in ("report", "render"):
            assert "--out-dir" not in commands.os_error_line(err, command)


# ----------------------------------------------------------------------------- 2, 4: a run's files


def _run_dir(tmp_path: Path, name: str = "r") -> Path:
    config = cfg.load_config("quick", [f"run.out_dir={tmp_path}", f"run.name={name}"])
    return rundir.create(config, {"mujoco": "3.3.0", "jax": "0.7.0"})


def test_an_edited_config_is_refused_without_a_checkpoint(tmp_path):
    # 2b: with checkpoint.npz gone nothing was compared
    run = _run_dir(tmp_path)
    rundir.load_run_config(run)  # as made: fine
    text = (run / rundir.CONFIG).read_text()
    was = yaml.safe_load(text)["evolution"]["population"]
    edited = yaml.safe_load(text)
    edited["evolution"]["population"] = was + 1
    (run / rundir.CONFIG).write_text(yaml.safe_dump(edited))
    line = refused(
        r"config.yaml was changed after the run .* setup.json's .* "
        rf"evolution.population is {was + 1} there, {was} in the run",
        rundir.load_run_config,
        run,
        error=rundir.RunDirError,
    )
    assert "versions.json" not in line
    (run / rundir.CONFIG).write_text(text)
    (run / rundir.SETUP).write_text('{"experiment_hash": 5}')
    refused(
        r"setup.json is unreadable or corrupt .* remove it",
        rundir.load_run_config,
        run,
        error=rundir.RunDirError,
    )


def test_extending_and_run_settings_keep_the_setup(tmp_path):
    run = _run_dir(tmp_path)
    text = (run / rundir.CONFIG).read_text()
    (run / rundir.CONFIG).write_text(text.replace("chunk: 5", "chunk: 3"))
    config = rundir.load_run_config(run, ["evolution.generations=40"])
    assert config.evolution.generations == 40 and config.run.chunk == 3
    setup = json.loads((run / rundir.SETUP).read_text())
    assert setup["experiment_hash"] == cfg.experiment_hash(config)


@pytest.mark.parametrize("run", ["docs/quick_run", "docs/thesis_small_report"])
def test_committed_runs_without_setup_json_still_load(run):
    # a run directory older than setup.json (and without its checkpoint): nothing to compare
    assert not (REPO / run / rundir.SETUP).exists()
    res = rundir.load_results(REPO / run)
    assert res.config == cfg.load_config(REPO / run / rundir.CONFIG)


@pytest.mark.parametrize(
    ("text", "words"),
    [("garbage", "unreadable or corrupt"), ("[1, 2]", "holds list"),
     ('{"mujoco": 3.3}', "its mujoco is 3.3, not a version string"), (None, "it is missing")],
)  # fmt: skip
def test_an_unreadable_versions_json_refuses_the_resume(tmp_path, text, words):
    # 2c: a corrupt or missing versions.json skipped the physics-version guard
    run = _run_dir(tmp_path)
    if text is None:
        (run / rundir.VERSIONS).unlink()
    else:
        (run / rundir.VERSIONS).write_text(text)
    line = refused(re.escape(words), rundir.checked_versions, run, error=rundir.RunDirError)
    assert rundir.load_versions(run) == {}  # a report goes on without them
    assert "start a new run" in line


@pytest.mark.parametrize("label", ["../outside", "/tmp/abs", "..", ".", "a/b", "link"])
def test_sweep_points_stay_inside_the_sweep(tmp_path, label):
    # 4: a point ../outside or /abs made `study --resume` write outside the sweep
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "ok").mkdir()
    (sweep / "link").symlink_to(tmp_path)
    (sweep / "sweep.json").write_text(json.dumps({"points": ["ok", label]}))
    refused(
        "is not a folder inside the sweep", rundir.sweep_points, sweep, error=rundir.RunDirError
    )
    (sweep / "sweep.json").write_text(json.dumps({"points": ["ok"]}))
    assert rundir.sweep_points(sweep) == ["ok"]


def test_a_report_is_refused_while_the_run_holds_its_lock(tmp_path):
    # 5: report and render took no lock; a summary made mid-run read "the run stopped"
    run = _run_dir(tmp_path)
    with rundir.lock(run):
        for doing in ("reporting it", "rendering it"):
            with pytest.raises(
                rundir.RunDirError, match=f"in use by another evoloco process.*before {doing}"
            ):
                with rundir.reading(run, doing):
                    pass
    with rundir.reading(run, "reporting it"):
        pass


# ----------------------------------------------------------------------------- 1: videos


@pytest.mark.parametrize(
    ("out", "fmt", "words"),
    [("DIR", None, "is a folder"), ("x.avi", None, "writes .mp4 or .gif"),
     ("y.mp4", "gif", "is .mp4 but --format is gif: name it y.gif"),
     ("no/x.mp4", None, "does not exist")],
)  # fmt: skip
def test_bad_render_outputs_are_usage_errors(tmp_path, monkeypatch, out, fmt, words):
    # 7e: --format gif --output y.mp4 wrote an MP4; 8b: DIR and x.avi were blamed on OpenGL
    monkeypatch.chdir(tmp_path)
    (tmp_path / "DIR").mkdir()
    refused(re.escape(words), render.output_path, out, fmt)
    assert render.output_path("v.GIF", None) == (Path("v.GIF"), "gif")
    assert render.output_path(None, None) == (None, "mp4")


def _frames(count=12, h=64, w=80):
    frames = np.zeros((count, h, w, 3), np.uint8)
    for i in range(count):
        frames[i, 10:40, 5 * i : 5 * i + 20] = (230, 40, 40)
    return frames


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_a_written_video_is_probed(tmp_path, suffix):
    path = render.write_video(_frames(), tmp_path / f"v{suffix}", render.playback_fps(suffix, 30))
    frames, fps = render.probe_video(path)
    assert frames == 12 and fps == pytest.approx(render.playback_fps(suffix, 30), rel=0.01)
    render._check_video(path, 12, render.playback_fps(suffix, 30), tmp_path / "final")
    with pytest.raises(render.RenderError, match="holds 12 frames"):
        render._check_video(path, 13, render.playback_fps(suffix, 30), tmp_path / "final")
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])  # a disk that filled up
    refused(
        "not a whole video|holds [0-9]+ frames",
        render._check_video,
        cut,
        12,
        30.0,
        cut,
        error=render.RenderError,
    )


def test_a_truncated_mp4_is_what_ffmpeg_calls_unplayable(tmp_path):
    # the reference: ffmpeg itself fails to decode the cut file ("moov atom not found")
    import imageio_ffmpeg

    path = render.write_video(_frames(), tmp_path / "v.mp4", 30)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(path.read_bytes()[:200])
    proc = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(cut), "-f", "null", "-"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert "moov atom not found" in proc.stderr
    refused("is not a whole video", render.probe_video, cut, error=render.RenderError)


def test_checkpoint_generation_and_setups_of_a_missing_checkpoint(tmp_path):
    run = _run_dir(tmp_path)
    assert rundir.checkpoint_generation(run / rundir.CHECKPOINT) == 0
    kinds = [(where, kind) for where, kind, _, _ in rundir.recorded_setups(run)]
    assert kinds == [(rundir.SETUP, "experiment")]
    (run / rundir.SETUP).unlink()
    assert rundir.recorded_setups(run) == []  # a run directory older than both: nothing to check

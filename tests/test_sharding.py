"""One study over several devices (evoloco.devices): 4 forced CPU host devices in a subprocess.

MJX-Warp and plain C simulate every world alone (batch-invariant), so 4 devices, 2 and 1 must give
bit-identical histories, checkpoints and best genomes, and a run checkpointed on 4 devices
resumes on 1 and on 2 to the same bits. MJX-JAX rounds its batched solver differently for
another batch size, so 4 devices match 1 to float rounding only (atol 1e-5 m on f1). The
two-process (multi-host) test is slow: `pytest -m multihost tests/test_sharding.py` runs it.
"""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # several devices and hosts

JOB = str(Path(__file__).with_name("sharding_job.py"))
ROOT = Path(__file__).resolve().parent.parent


CACHE = {"JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}  # the resume on 1 reuses "one"'s


def job_env(num_devices: int, cache: Path, **more: str) -> dict[str, str]:
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(cache), **CACHE)
    env.update(more)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={num_devices}"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def assert_same_files(a: Path, b: Path) -> None:
    for name in ("checkpoint.npz", "history.npz", "best_genomes.npz"):
        x, y = arrays(a / name), arrays(b / name)
        assert x.keys() == y.keys(), name
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], err_msg=f"{b.name}/{name}: {k}")


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    pytest.importorskip("warp")
    out = tmp_path_factory.mktemp("sharding")
    result = subprocess.run(
        [sys.executable, JOB, str(out)],
        env=job_env(4, out / "jax_cache"),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    return out, result.stderr, json.loads((out / "result.json").read_text())


def test_warp_on_4_devices_is_bit_identical_to_1_and_resumes_on_1_and_on_2(job):
    out, log, _ = job
    assert "evoloco: 1 device (cpu): cpu:0\n" in log
    assert "evoloco: 2 devices (cpu): cpu:0 cpu:1\n" in log
    assert "evoloco: 4 devices (cpu): cpu:0 cpu:1 cpu:2 cpu:3\n" in log
    history = arrays(out / "one" / "history.npz")
    assert history["best_distance"].shape == (4, 1, 2, 3) and np.all(history["best_distance"] > 0)
    # 42 creatures (11 per device on 4, 2 of padding; 21 on 2); generations 1-2 on 4 devices,
    # 3-4 on 1 or on 2
    stopped = arrays(out / "four" / "checkpoint.npz")  # what the resumed runs start from
    np.testing.assert_array_equal(stopped["history/generation"], [1, 2])
    np.testing.assert_array_equal(stopped["history/best_distance"], history["best_distance"][:2])
    assert_same_files(out / "one", out / "four_then_1")
    assert_same_files(out / "one", out / "four_then_2")


def test_c_on_4_devices_is_bit_identical_to_1(job):
    out, log, _ = job
    assert (out / "c_1" / "config.yaml").read_text().count("impl: c") == 1
    assert np.all(arrays(out / "c_1" / "history.npz")["best_distance"] > 0)
    assert_same_files(out / "c_1", out / "c_4")


def test_jax_on_4_devices_matches_1_to_rounding_and_comes_out_replicated(job):
    one, four = job[2]["jax"]["1"], job[2]["jax"]["4"]
    assert one["devices"] == [0] and four["devices"] == [0, 1, 2, 3]
    assert one["replicated"] and four["replicated"]
    assert four["described"] == "4 devices (cpu): cpu:0 cpu:1 cpu:2 cpu:3"
    # 14 creatures: 4 per device on 4 (2 of padding) against one batch of 14
    obj1, obj4 = np.array(one["objectives"]), np.array(four["objectives"])
    assert obj1.shape == (2, 7, 2)
    np.testing.assert_array_equal(obj1[..., 1], obj4[..., 1])  # hidden units: exact
    np.testing.assert_allclose(obj1[..., 0], obj4[..., 0], rtol=0, atol=1e-5)


def test_only_the_fitness_crosses_devices(job):
    """Generation 0 on 4 devices gathers distance and hidden units (16 padded float32 each) and
    moves no genome: no all-to-all, no collective-permute, nothing larger."""
    one, four = job[2]["jax"]["1"], job[2]["jax"]["4"]
    assert one["collectives"] == {}
    assert set(four["collectives"]) == {"all-gather"}, four["collectives"]
    assert four["collectives"]["all-gather"]["bytes"] <= 16 * (4 + 4 + 1)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.multihost
def test_two_processes_of_two_devices_match_one_device(job, tmp_path):
    """Two processes on localhost (the CPU backend's gloo collectives), each with 2 devices."""
    out = job[0]
    address = f"127.0.0.1:{free_port()}"
    procs = []
    for pid, out_dir in ((0, tmp_path / "primary"), (1, tmp_path / "secondary")):
        more = dict(JAX_COORDINATOR_ADDRESS=address, JAX_NUM_PROCESSES="2", JAX_PROCESS_ID=str(pid))
        cmd = [sys.executable, JOB, "host", str(out_dir), "two_hosts"]
        procs.append(
            subprocess.Popen(
                cmd, env=job_env(2, out / "jax_cache", **more), stderr=subprocess.PIPE, text=True
            )
        )
    logs = [p.communicate(timeout=900)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], logs[0][-3000:] + logs[1][-3000:]
    assert "4 devices on 2 processes (cpu): cpu:0 cpu:1 cpu:" in logs[0]
    assert not (tmp_path / "secondary").exists()  # process 1 writes nothing
    assert_same_files(out / "one", tmp_path / "primary" / "two_hosts")

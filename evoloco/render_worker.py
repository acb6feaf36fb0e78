"""The render worker's entry point (`python -m evoloco.render_worker JOB`): one process per OpenGL
backend tried, started by evoloco.render.render_gait with MUJOCO_GL set for it.

Before anything heavy is imported (MuJoCo, JAX: seconds), it arranges to die with its caller: the
kernel sends it SIGTERM when the caller exits however it exits (Linux: PR_SET_PDEATHSIG), and then
it removes the job's temporary folder and ends its process group (itself and its encoder), so a
killed `evoloco render` leaves no worker that writes a video later and no temporary folder.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import json
import os
import shutil
import signal
import sys
from pathlib import Path
from typing import Any

PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int, folder: Path) -> None:
    """On the caller's death (or SIGTERM), remove `folder` and kill this process group."""

    def end(signum: int, frame: Any) -> None:
        shutil.rmtree(folder, ignore_errors=True)
        os.killpg(0, signal.SIGKILL)

    signal.signal(signal.SIGTERM, end)
    with contextlib.suppress(AttributeError, OSError):  # Linux only; elsewhere the caller waits
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # the caller died before the line above
        end(signal.SIGTERM, None)


def main(argv: list[str]) -> int:
    job = Path(argv[0])
    die_with_parent(json.loads(job.read_text())["parent"], job.parent)
    render = importlib.import_module("evoloco.render")  # heavy (MuJoCo): once it is safe
    return render.worker(job)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

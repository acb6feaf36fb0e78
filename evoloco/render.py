"""Video of a gait with MuJoCo's offscreen renderer: MP4 (H.264 via imageio-ffmpeg) or GIF.

MuJoCo picks its OpenGL backend once, when `mujoco` is imported, from the MUJOCO_GL environment
variable. So frames are rendered in a fresh Python process (`python -m evoloco.render --worker`)
for each backend tried (the `evoloco` command itself runs with MUJOCO_GL=disable), in this
order: $MUJOCO_GL if the user set it, else "egl" (NVIDIA's EGL on a GPU
machine; Mesa's EGL, software llvmpipe, on a CPU machine), then "osmesa". A machine without
either fails with a RenderError that says what to install:

    GPU machine:  the NVIDIA driver provides libEGL_nvidia; `apt-get install libegl1`
    CPU machine:  `apt-get install libegl1 libgl1-mesa-dri` (Mesa EGL) or
                  `apt-get install libosmesa6` and `export MUJOCO_GL=osmesa`

The camera is a free camera that tracks the torso (the body of the free joint) from the
front-left; the floor gets a checker texture (rendering only) so that motion shows.

The video plays at the frame rate asked for (run.fps, --fps), in real time: frame i shows the
control step nearest to time i / fps (`frame_steps`).

Every video is checked before it is announced: the worker writes it under a temporary name in a
folder beside the output (`.NAME.<random>.render/`), the caller probes it (frame count, frame rate,
duration) and only then renames it into place, so that a full or read-only disk never leaves a
missing or unplayable file announced, and no good video is replaced by a bad one. The worker dies
with its caller (Linux: PR_SET_PDEATHSIG) and then removes the temporary folder and its encoder, so
a killed `render` leaves no worker behind that writes a video later (evoloco.render_worker).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from evoloco import config as config_mod
from evoloco import creature, environ, report, rundir

BACKENDS = ("egl", "osmesa")
INSTALL_HINT = (
    "install an offscreen OpenGL: on a GPU machine the NVIDIA driver's EGL (apt-get install "
    "libegl1); on a CPU machine Mesa (apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
    "(apt-get install libosmesa6, then export MUJOCO_GL=osmesa)"
)


FORMATS = ("mp4", "gif")
WRITE_FAILED = 3  # the worker's exit code when the frames were made but the video not written


class RenderError(RuntimeError):
    """No frames or no video could be made; the message says why and what to install."""


def playback_fps(suffix: str, fps: float) -> float:
    """The frame rate a video of `suffix` plays at when `fps` is asked for: fps for an MP4; for a
    GIF, whose frame delays are whole hundredths of a second (2 at least), 100 / round(100 / fps)
    (30 asked: 33.3)."""
    if suffix.lstrip(".").lower() != "gif":
        return float(fps)
    return 100.0 / min(50, max(2, round(100.0 / fps)))


def frame_steps(num_states: int, control_dt: float, fps: float) -> np.ndarray:
    """The control steps shown, (F,) int: frame i shows the state nearest to time i / fps, over
    the num_states states (control steps 0 .. num_states - 1, control_dt apart), so that the
    video plays at `fps` frames per second in real time."""
    last = (num_states - 1) * control_dt
    count = int(np.floor(last * fps + 1e-9)) + 1
    return np.minimum(np.rint(np.arange(count) / (fps * control_dt)).astype(int), num_states - 1)


# ----------------------------------------------------------------------------- in the worker


def visual_model(spec: Any) -> Any:
    """The creature's MjModel for rendering: the physics model plus a checkered floor, so that
    motion shows against the ground (2 cm squares for the 4 cm torso). Falls back to the plain
    model if the floor cannot be dressed."""
    try:
        s = mujoco.MjSpec.from_string(creature.model_xml(spec))
        s.add_texture(
            name="evoloco_grid",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            width=256,
            height=256,
            rgb1=[0.82, 0.85, 0.88],
            rgb2=[0.68, 0.72, 0.76],
            mark=mujoco.mjtMark.mjMARK_EDGE,
            markrgb=[0.5, 0.55, 0.6],
        )
        squares_per_metre = 1.0 / spec.torso_size[0]
        mat = s.add_material(
            name="evoloco_grid", texrepeat=[squares_per_metre] * 2, texuniform=True, reflectance=0.1
        )
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "evoloco_grid"
        s.geom("floor").material = "evoloco_grid"
        return s.compile()
    except Exception:  # any spec problem: the plain model renders too
        return creature.build_model(spec)


def tracking_camera(model: Any, distance: float | None = None) -> Any:
    """A free camera that follows the torso (the free joint's body) from the front-left."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    cam.trackbodyid = int(model.jnt_bodyid[free[0]]) if free else 1
    cam.distance = distance or 3.3 * float(model.stat.extent)
    cam.azimuth, cam.elevation = 120.0, -25.0
    return cam


def render_frames(
    model: Any, qpos: np.ndarray, width: int, height: int, camera: str | None = None
) -> np.ndarray:
    """uint8 frames (T, height, width, 3) of the poses qpos (T, nq). Needs a GL context.

    camera: the name of a model camera, or None for tracking_camera(model).
    """
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=height, width=width)
    cam: Any
    if camera is not None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) >= 0:
        cam = camera
    else:
        cam = tracking_camera(model)
    frames = np.empty((len(qpos), height, width, 3), np.uint8)
    try:
        for i, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            frames[i] = renderer.render()
    finally:
        renderer.close()
    return frames


def write_video(frames: np.ndarray, path: Path, fps: float) -> Path:
    """MP4 for a .mp4 path (falls back to .gif if the encoder is missing), GIF for .gif."""
    import imageio.v2 as imageio  # optional heavy dependency: only videos need it

    path = Path(path)
    if path.suffix == ".mp4":
        try:
            with imageio.get_writer(
                path,
                fps=fps,
                codec="libx264",
                quality=8,
                pixelformat="yuv420p",
                macro_block_size=16,
                ffmpeg_log_level="error",
            ) as w:
                for f in frames:
                    w.append_data(f)
            return path
        except OSError:
            raise
        except Exception as err:  # any other ffmpeg problem: fall back to GIF
            print(f"evoloco: no MP4 ({type(err).__name__}: {err}); writing a GIF", file=sys.stderr)
            path.unlink(missing_ok=True)
            path = path.with_suffix(".gif")
    # whole milliseconds: a float such as 30.000000000000004 is written as 20 ms
    imageio.mimsave(path, list(frames), duration=round(1000.0 / fps), loop=0)
    return path


def worker(job_path: Path) -> int:
    """Render a job (render_gait writes it) in this process (evoloco.render_worker runs it):
    prints the video's path as a JSON line; exit code WRITE_FAILED where it could not be written."""
    job = json.loads(Path(job_path).read_text())
    spec = creature.QuadrupedSpec(
        **{k: tuple(v) if isinstance(v, list) else v for k, v in job["creature"].items()}
    )
    model = visual_model(spec)
    with np.load(job["gait"], allow_pickle=False) as z:
        qpos = z["qpos"]
    steps = frame_steps(len(qpos), job["dt"], job["fps"])
    frames = render_frames(model, qpos[steps], job["width"], job["height"])
    try:
        out = write_video(frames, Path(job["out"]), job["fps"])
    except OSError as err:  # the disk: no other OpenGL backend would help
        print(json.dumps({"errno": err.errno, "error": err.strerror or str(err)}))
        return WRITE_FAILED
    print(json.dumps({"path": str(out), "frames": len(frames)}))
    return 0


# ----------------------------------------------------------------------------- in the caller


def probe_video(path: Path) -> tuple[int, float]:
    """(frames, frames per second) of a written MP4 or GIF, read back by decoding it;
    RenderError for a file that is not a whole video (an MP4 cut short: "moov atom not found")."""
    path = Path(path)
    try:
        if path.suffix == ".gif":
            from PIL import Image  # noqa: PLC0415 - Pillow comes with imageio

            with Image.open(path) as im:
                count, durations = 0, []
                for i in range(im.n_frames):
                    im.seek(i)
                    durations.append(im.info.get("duration", 0))
                    count += 1
            fps = 1000.0 * count / sum(durations) if sum(durations) else 0.0
            return count, fps
        import imageio_ffmpeg  # noqa: PLC0415 - optional heavy dependency: only videos need it

        reader = imageio_ffmpeg.read_frames(str(path))
        meta = next(reader)
        reader.close()
        count, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
        return int(count), float(meta.get("fps", 0.0))
    except Exception as err:  # any decoder problem: not a whole video
        lines = [ln for ln in str(err).splitlines() if ln.strip()]
        raise RenderError(
            f"{path} is not a whole video ({lines[-1] if lines else type(err).__name__})"
        ) from None


def _write_failed(folder: Path, final: Path, detail: str) -> Exception:
    """The error for a video the encoder could not write whole: ENOSPC where the disk is full
    (the encoder's own words are a broken pipe or a cut file), else a RenderError."""
    stat = os.statvfs(folder)
    if stat.f_bavail * stat.f_frsize < 2**20:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(final))
    return RenderError(f"the video could not be written whole ({detail}); {final} is unchanged")


def _check_video(path: Path, frames: int, fps: float, final: Path) -> None:
    """Refuse (OSError ENOSPC for a full disk, else RenderError) a written video whose frames or
    frame rate are not those rendered."""
    try:
        got, got_fps = probe_video(path)
    except RenderError as err:
        raise _write_failed(path.parent, final, str(err)) from None
    if got != frames or abs(got_fps - fps) > 0.05 * fps:
        raise RenderError(
            f"the video written holds {got} frames at {got_fps:.2f} fps, not the {frames} at "
            f"{fps:.2f} rendered; nothing was written to {final}"
        )


def _job_folder(out: Path) -> Path:
    """A new temporary folder beside `out` (same disk: the video is renamed, not copied); an
    OSError (read-only, full) names `out`'s folder."""
    folder = out.parent / f".{out.name}.{secrets.token_hex(6)}.render"
    try:
        folder.mkdir()
    except OSError as err:
        raise OSError(err.errno, err.strerror, str(out.parent)) from None
    return folder


def _run_worker(job: Path, env: dict[str, str], timeout: float) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of one render worker; on a timeout it and its encoder are
    killed and the exit code is None."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "evoloco.render_worker", str(job)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: it and ffmpeg end together
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except BaseException:
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    return proc.returncode, out, err


def render_gait(
    gait_path: Path,
    creature: dict[str, Any],
    out: Path,
    *,
    dt: float,
    width: int = 640,
    height: int = 480,
    fps: int = 30,
    backends: tuple[str, ...] | None = None,
    timeout: float = 600,
) -> Path:
    """Render gait.npz's qpos to `out` in a child process per GL backend; return the file
    written, after probing it (a .gif beside `out` where no H.264 encoder is available).

    Raises:
      RenderError: every backend failed (the message names them and what to install), or the
        video written is not whole.
      OSError: the video could not be written (a full or read-only disk), naming the file.
    """
    if backends is None:
        requested = environ.gl_backend()
        backends = (requested,) if requested else BACKENDS
    out = Path(out)
    errors = []
    folder = _job_folder(out)
    try:
        job = folder / "job.json"
        rate = playback_fps(out.suffix, fps)
        with np.load(gait_path, allow_pickle=False) as z:
            frames = len(frame_steps(len(z["qpos"]), dt, rate))
        spec = {
            "creature": creature,
            "gait": str(Path(gait_path).resolve()),
            "out": str((folder / f"video{out.suffix}").resolve()),
            "dt": dt,
            "width": width,
            "height": height,
            "fps": rate,
            "parent": os.getpid(),
        }
        job.write_text(json.dumps(spec))
        for backend in backends:
            env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
            env.pop("EVOLOCO_MUJOCO_GL", None)
            if backend not in ("egl", "osmesa"):
                env.pop("PYOPENGL_PLATFORM")
            try:
                code, stdout, stderr = _run_worker(job, env, timeout)
            except subprocess.TimeoutExpired:
                errors.append(f"{backend}: timed out after {timeout:.0f} s")
                continue
            said = [json.loads(ln) for ln in stdout.splitlines() if ln.startswith("{")]
            if code == WRITE_FAILED and said:
                if said[-1]["errno"] in (errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT):
                    raise OSError(said[-1]["errno"], said[-1]["error"], str(out))
                raise _write_failed(folder, out, said[-1]["error"])
            if code == 0 and said:
                written = Path(said[-1]["path"])
                final = out.with_suffix(written.suffix)
                _check_video(written, frames, playback_fps(written.suffix, fps), final)
                os.replace(written, final)
                return final
            tail = [ln for ln in stderr.strip().splitlines() if ln.strip()]
            errors.append(f"{backend}: {tail[-1] if tail else f'exit code {code}'}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    raise RenderError(
        "offscreen rendering failed with every OpenGL backend tried ("
        + "; ".join(errors)
        + f"). To fix: {INSTALL_HINT}"
    )


FLAGS = {"video_width": "--width", "video_height": "--height", "fps": "--fps"}


def video_settings(
    config: config_mod.Config, width: int | None, height: int | None, fps: int | None
) -> tuple[int, int, int]:
    """(width, height, fps): those given, checked as run.video_width, run.video_height and run.fps
    are (RenderError names the flag), the run's own where None."""
    given = {"video_width": width, "video_height": height, "fps": fps}
    try:
        r = config_mod.replace(config, run={k: v for k, v in given.items() if v is not None}).run
    except config_mod.ConfigError as err:
        message = str(err)
        for key, flag in FLAGS.items():
            message = message.replace(f"run.{key}", flag)
        raise config_mod.ConfigError(message) from None
    return r.video_width, r.video_height, r.fps


def output_path(out: str | Path | None, fmt: str | None) -> tuple[Path | None, str]:
    """(--output as a path or None, the format): the format is --format, else --output's suffix,
    else mp4. ConfigError (a bad command line) for a folder, a missing folder, a suffix evoloco
    does not write, or one that disagrees with --format."""
    if out is None:
        return None, fmt or "mp4"
    out = Path(out).expanduser()
    if out.is_dir():
        raise config_mod.ConfigError(
            f"--output {out} is a folder: give a file name, e.g. {out / 'best_gait.mp4'}"
        )
    if not out.parent.is_dir():
        raise config_mod.ConfigError(f"--output {out}: folder {out.parent} does not exist")
    suffix = out.suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise config_mod.ConfigError(
            f"--output {out}: evoloco writes .mp4 or .gif videos, not {out.suffix or 'no suffix'}"
        )
    if fmt is not None and fmt != suffix:
        raise config_mod.ConfigError(
            f"--output {out} is .{suffix} but --format is {fmt}: name it "
            f"{out.with_suffix('.' + fmt).name}, or drop --format"
        )
    return out, suffix


def render_run(
    run_dir: str | Path,
    config: Any = None,
    *,
    algorithm: str | None = None,
    architecture: str | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    width: int | None = None,
    height: int | None = None,
    fps: int | None = None,
    fmt: str | None = None,
) -> Path:
    """Video of the best gait of a run (or of the best matching algorithm/architecture/seed).

    Raises:
      ConfigError: a bad --output, --format, --width, --height or --fps (before anything runs).
      RenderError, OSError: see render_gait.
    """
    out, fmt = output_path(out, fmt)
    res = rundir.load_results(run_dir, config)
    run_dir = res.run_dir
    width, height, fps = video_settings(res.config, width, height, fps)
    default = algorithm is None and architecture is None and seed is None
    if default and (run_dir / rundir.GAIT).is_file():
        gait_path = run_dir / rundir.GAIT
        name = "best_gait"
    else:
        index = report.select_experiment(res, algorithm, architecture, seed)
        a, t, s = index
        name = (
            "best_gait"
            if default
            else (f"gait_{res.algorithms[a]}_{res.architectures[t]}_seed{res.seeds[s]}")
        )
        gait_name = rundir.GAIT if default else f"{name}.npz"
        gait_path = report.write_gait(res, index, name=gait_name)
    gait = rundir.load_gait(gait_path)
    out = out or run_dir / f"{name}.{fmt}"
    creature = {
        k: list(v) if isinstance(v, tuple) else v
        for k, v in dataclasses.asdict(res.config.creature).items()
    }
    return render_gait(
        gait_path, creature, out, dt=float(gait["dt"]), width=width, height=height, fps=fps
    )

"""An animation of a trained run's controller:

    python -m snake_rl.render RUN_DIR [--checkpoint last|best] [--out FILE.mp4|.gif] [--force]
                              [--trajectory NAME|ROW] [--duration S] [--start-seed S] [--fps F]

* model-based runs (``snake_arm``): the greedy actor regulating the arm from one random start of
  the run's evaluation (seed ``--start-seed``, default the run's evaluation seed: its first
  evaluation start), the target posture dashed, the tip's path so far, the reward so far;
* data-driven runs (``dataset_tracking``): closed-loop tracking of one database trajectory
  (``--trajectory``: a name of the database or a row; default the first held-out row) by the
  database's controller with the learned corrector as its set-point, the desired path beside the
  measured tip path, the tip error.

Frames come from :mod:`snake_rl.envs.render` (3-D, axes in metres, legend, time stamp). The file is
MP4 when an ffmpeg is found (``ffmpeg`` on the PATH, else the ``imageio-ffmpeg`` package's), else
GIF (Pillow); default ``RUN_DIR/render.mp4`` / ``render.gif``. It is written atomically and an
existing file is kept unless ``--force``. A run trained with ``logger=wandb`` also gets the video
in a wandb run ``job_type=render`` of the run's group. Bad input prints one line and exits 2.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch
import wandb
from PIL import Image
from torchrl.envs.utils import ExplorationType, set_exploration_type

from snake_rl.cli.runs import load_run
from snake_rl.controllers import closed_loop
from snake_rl.data.build import make_arm
from snake_rl.envs.render import ArmRenderer, RenderConfig
from snake_rl.errors import UserError
from snake_rl.evaluation.mismatch import actor_setpoint_fn
from snake_rl.evaluation.tracking import controller_factory, robot_factory
from snake_rl.tasks import eval_seed
from snake_rl.tasks.database import database, database_trajectories, rows
from snake_rl.training.logging import group_name, init_wandb

#: Frame rate cap (frames per second) of a model-based animation played in real time.
MAX_FPS = 30.0
#: Frames per second of a data-driven animation (one frame per database sample).
TRACKING_FPS = 10.0
#: Points of the desired path drawn in a data-driven animation.
PATH_POINTS = 400


def ffmpeg_exe() -> Optional[str]:
    """An ffmpeg executable: the PATH's, else imageio-ffmpeg's bundled one, else None."""
    exe = shutil.which("ffmpeg")
    if exe:
        return exe
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # not installed, or its binary is missing
        return None


def _write_mp4(frames: Sequence[np.ndarray], path: Path, fps: float, exe: str) -> None:
    h, w = frames[0].shape[:2]
    cmd = [
        exe,
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{w}x{h}",
        "-r",
        f"{fps:g}",
        "-i",
        "-",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-f",
        "mp4",
        str(path),
    ]
    proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames), capture_output=True)
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg ({exe}) failed: {proc.stderr.decode(errors='replace')[-500:]}")


def _write_gif(frames: Sequence[np.ndarray], path: Path, fps: float) -> None:
    images = [Image.fromarray(f) for f in frames]
    images[0].save(
        path, format="GIF", save_all=True, append_images=images[1:], duration=max(int(round(1000.0 / fps)), 20), loop=0
    )


def write_video(frames: Sequence[np.ndarray], out: Path, fps: float, force: bool = False) -> Path:
    """``frames`` (HxWx3 uint8) to ``out`` (.mp4: needs an ffmpeg; .gif: Pillow), atomically."""
    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".mp4", ".gif"):
        raise UserError(f"--out must end in .mp4 or .gif, got {out}")
    if out.exists() and not force:
        raise UserError(f"{out} exists: pass --force to overwrite it")
    if not frames:
        raise UserError("no frame to write")
    exe = ffmpeg_exe() if kind == ".mp4" else None
    if kind == ".mp4" and exe is None:
        raise UserError(f"{out}: MP4 needs ffmpeg (on the PATH, or pip install imageio-ffmpeg); use a .gif name")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp-{os.getpid()}{kind}")
    try:
        _write_mp4(frames, tmp, fps, exe) if exe else _write_gif(frames, tmp, fps)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


# ----------------------------------------------------------------------------- the two kinds of runs
def model_based_frames(run, seed: int, renderer_config=None) -> tuple[list[np.ndarray], float]:
    """Frames of the greedy actor regulating one arm from the start drawn with ``seed``, and the
    real-time frame rate (1 / dt, at most :data:`MAX_FPS`)."""
    cfg = run.cfg
    env = run.task.make_env(cfg.env, 1, seed=int(seed))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(run.task.episode_steps(cfg.env), run.actor, break_when_any_done=True)[0]
        dyn, core = env.core.dynamics, env.core
        qs = torch.cat([td["q"][:1], td["next", "q"]])
        joints = dyn.forward_kinematics(qs)  # (T + 1, n + 1, 3); per-row scaled lengths broadcast
        target = dyn.forward_kinematics(core.q_target)[0]
    rewards = torch.cat([torch.zeros(1), td["next", "reward"].reshape(-1).double().cumsum(0)]).tolist()
    dt = float(cfg.env.dt)
    renderer = ArmRenderer.for_dynamics(
        dyn, renderer_config or RenderConfig(), title=f"{cfg.run_name}: greedy actor, model-based regulation"
    )
    frames = [
        renderer.frame(
            joints[k],
            target_joints=target,
            target_tip=target[-1],
            measured_path=joints[: k + 1, -1],
            t=k * dt,
            text=f"reward so far {rewards[k]:9.2f}",
        )
        for k in range(len(qs))
    ]
    renderer.close()
    env.close()
    return frames, min(1.0 / dt, MAX_FPS)


def _trajectory_row(db, cfg_env, trajectory: Optional[str]) -> int:
    names = db.trajectory_names
    if trajectory is None:
        train, held = rows(cfg_env, db.n_trajectories)
        return (held or train)[0]
    if trajectory in names:
        return names.index(trajectory)
    if trajectory.isdigit() and int(trajectory) < db.n_trajectories:
        return int(trajectory)
    raise UserError(f"--trajectory must be a row in [0, {db.n_trajectories - 1}] or one of {names}, got {trajectory!r}")


def data_driven_frames(
    run, trajectory: Optional[str] = None, duration: Optional[float] = None, renderer_config=None
) -> tuple[list[np.ndarray], float]:
    """Frames of closed-loop tracking of one database trajectory with the learned corrector."""

    cfg = run.cfg
    db = database(cfg.env)
    build = db.meta.get("config") or {}
    if "controller" not in build:
        raise UserError(
            f"{cfg.env.database}: the database has no build config (not made by snake_rl.data.build), "
            "so its controller cannot be rebuilt"
        )
    row = _trajectory_row(db, cfg.env, trajectory)
    dyn = make_arm(build)
    (traj,), (source,) = database_trajectories(db, [row], dyn)
    controller = controller_factory(build)(dyn)
    robot = robot_factory(build)(1)  # the database's robot (the ideal one for an ideal-plant database)
    duration = float(duration or build["duration"])
    try:
        td = closed_loop(
            dyn,
            controller,
            [traj],
            duration,
            control_dt=build["control_dt"],
            sample_dt=build["sample_dt"],
            setpoint_fn=actor_setpoint_fn(run.actor, run.env.action_low, run.env.action_high),
            plant=robot,
        )[0]
    except ValueError as exc:  # --duration not a multiple of the sample time, a path out of reach
        raise UserError(f"--duration {duration:g}: {exc}") from None
    with torch.no_grad():  # the robot's true links (its own lengths, at the link angles), not the readings
        joints = robot.dyn.forward_kinematics(td["q_link"].to(robot.dyn.dtype))
    desired = traj.positions(torch.linspace(0.0, duration, PATH_POINTS, dtype=torch.float64))
    err = (td["x_tip"] - td["x_des"]).norm(dim=-1)
    name = db.trajectory_names[row]
    renderer = ArmRenderer.for_dynamics(
        dyn,
        renderer_config or RenderConfig(),
        title=f"{cfg.run_name}: {build['controller']} + learned corrector, {name}",
    )
    frames = [
        renderer.frame(
            joints[k],
            desired_path=desired,
            measured_path=td["x_tip"][: k + 1],
            target_tip=td["x_des"][k],
            t=float(td["t"][k]),
            text=f"tip error {1e3 * float(err[k]):7.2f} mm ({source})",
        )
        for k in range(len(joints))
    ]
    renderer.close()
    return frames, TRACKING_FPS


# ----------------------------------------------------------------------------- wandb and the CLI
def log_to_wandb(run_dir: Path, cfg, video: Path) -> Optional[str]:
    """The video in a wandb run (``job_type=render``) of the training run's group; returns its dir."""
    info = {}
    summary = run_dir / "summary.json"
    if summary.is_file():
        info = json.loads(summary.read_text()).get("logger") or {}
    group = info.get("group") or cfg.logger.group or group_name(cfg.run_name, run_dir)
    wrun = init_wandb(
        project=info.get("project") or cfg.logger.project,
        group=group,
        job_type="render",
        name=f"{cfg.run_name}-seed{cfg.seed}-render",
        save_dir=str(run_dir),
        offline=bool(cfg.logger.offline),
        entity=cfg.logger.entity,
    )
    try:
        wrun.log({"render/video": wandb.Video(str(video))})
        return getattr(wrun, "dir", None)
    finally:
        wrun.finish()


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m snake_rl.render", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--checkpoint", default="last", choices=["last", "best"])
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="FILE.mp4 or FILE.gif (default RUN_DIR/render.mp4, or render.gif without ffmpeg)",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --out")
    p.add_argument("--trajectory", default=None, help="data-driven runs: a database trajectory name or row")
    p.add_argument("--duration", type=float, default=None, help="data-driven runs: seconds (default the database's)")
    p.add_argument(
        "--start-seed",
        type=int,
        default=None,
        help="model-based runs: seed of the start (default the run's evaluation seed)",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help=f"frames per second (default: real time, at most {MAX_FPS:g}; data-driven {TRACKING_FPS:g})",
    )
    p.add_argument("--no-wandb", action="store_true", help="do not log the video to wandb")
    p.add_argument("--threads", type=int, default=1)
    return p


def render(args: argparse.Namespace) -> Path:

    if args.fps is not None and not args.fps > 0:
        raise UserError(f"--fps must be > 0, got {args.fps}")
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 seconds, got {args.duration}")
    out = args.out or args.run_dir / ("render.mp4" if ffmpeg_exe() else "render.gif")
    if Path(out).exists() and not args.force:  # before any simulation
        raise UserError(f"{out} exists: pass --force to overwrite it")
    run = load_run(args.run_dir, args.checkpoint)
    if run.cfg.env.kind == "snake_arm":
        frames, fps = model_based_frames(run, eval_seed(run.cfg) if args.start_seed is None else args.start_seed)
    elif run.cfg.env.kind == "dataset_tracking":
        frames, fps = data_driven_frames(run, args.trajectory, args.duration)
    else:
        raise UserError(f"snake_rl.render draws snake_arm and dataset_tracking runs, not env.kind={run.cfg.env.kind!r}")
    out = write_video(frames, Path(out), args.fps or fps, force=args.force)
    print(f"{out}: {len(frames)} frames at {args.fps or fps:g} fps")
    if run.cfg.logger.backend == "wandb" and not args.no_wandb:
        where = log_to_wandb(args.run_dir, run.cfg, out)
        print(f"wandb: video logged ({where})")
    return out


def main(argv: Optional[Sequence[str]] = None) -> Path:
    args = parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        return render(args)
    except UserError as exc:
        print(f"snake_rl.render: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()

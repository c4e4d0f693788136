"""Frames of the arm (snake_rl.envs.render) and python -m snake_rl.render on tiny runs of both kinds."""

import numpy as np
import pytest
import torch
from PIL import Image

from snake_rl.config import compose
from snake_rl.envs import SnakeEnv
from snake_rl.envs.render import ArmRenderer, HumanViewer, RenderConfig, render_frame
from tests.tiny import TINY_DATA_DRIVEN, tiny_pid_database

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SMALL = RenderConfig(width=160, height=120, dpi=40)
TINY = [
    "env.max_steps=8",
    "env.tau_max=0.5",
    "env.init_q_range=[-0.2,0.2]",
    "train.num_envs=2",
    "train.updates_per_batch=2",
    "train.warmup_frames=8",
    "agent.batch_size=8",
    "buffer.capacity=512",
    "train.eval_envs=2",
    "train.progress=false",
    "train.plots=false",
    "train.eval_at=[]",
    "network.critic_obs_layers=[16,24]",
    "network.critic_action_layer=24",
    "network.actor_layers=[16,24]",
]


def _not_blank(frame):
    # a drawn arm: many distinct colours, and not one flat background
    return frame.std() > 5 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 20


def test_render_rows_gives_one_frame_per_row_of_the_right_shape():
    env = SnakeEnv(batch_size=[3], seed=0)
    env.rollout(4)
    frames = env.render_rows([0, 2], config=SMALL)
    assert frames.shape == (2, 120, 160, 3) and frames.dtype == np.uint8
    assert all(_not_blank(f) for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # different rows, different postures


def test_frames_follow_the_arm_and_draw_the_paths():
    env = SnakeEnv(batch_size=[1], seed=1, n_links=3)
    r = ArmRenderer.for_dynamics(env.core.dynamics, SMALL)
    a = render_frame(env.core, renderer=r)
    env.core.q = env.core.q + 0.8
    env.core.step_count += 10
    b = render_frame(env.core, renderer=r)
    assert a.shape == b.shape == (120, 160, 3) and not np.array_equal(a, b)
    path = np.array([[0.1, 0.2, 0.0], [0.2, 0.3, 0.1], [0.3, 0.2, 0.2]])
    c = render_frame(env.core, renderer=r, desired_path=path, measured_path=path[:2])
    assert not np.array_equal(b, c)  # the paths add pixels
    r.close()
    with pytest.raises(ValueError, match="row must be in"):
        render_frame(env.core, row=1)
    with pytest.raises(ValueError, match="finite"):
        ArmRenderer(1.0, SMALL).frame(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="RenderConfig.width"):
        RenderConfig(width=4)


def test_human_mode_without_a_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(RuntimeError, match="needs a display"):
        HumanViewer()


@pytest.fixture(scope="module")
def model_based_run(tmp_path_factory):
    from snake_rl.training import train

    run = tmp_path_factory.mktemp("mb") / "run"
    train(compose(["+experiment=model_based", *TINY, "train.episodes=2"]), str(run))
    return run


def _gif_frames(path):
    with Image.open(path) as im:
        frames = []
        for i in range(im.n_frames):
            im.seek(i)
            frames.append(np.asarray(im.convert("RGB")))
    return frames


def test_cli_writes_a_gif_of_a_model_based_run(model_based_run, tmp_path, capsys):
    from snake_rl.render import main

    out = main([str(model_based_run), "--out", str(tmp_path / "arm.gif")])
    frames = _gif_frames(out)
    assert len(frames) == 9  # the start and 8 steps
    assert frames[0].shape == (480, 640, 3) and _not_blank(frames[0])
    assert not np.array_equal(frames[0], frames[-1])
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically
    with pytest.raises(SystemExit) as exc:  # an existing file is kept
        main([str(model_based_run), "--out", str(out)])
    assert exc.value.code == 2 and "--force" in capsys.readouterr().err
    main([str(model_based_run), "--out", str(out), "--force", "--start-seed", "3"])


def test_cli_errors_are_one_line_and_exit_2(tmp_path, model_based_run, capsys):
    from snake_rl.render import main

    for argv in (
        [str(tmp_path / "missing")],
        [str(tmp_path)],
        [str(model_based_run), "--out", str(tmp_path / "a.avi")],
        [str(model_based_run), "--checkpoint", "best", "--fps", "0"],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("snake_rl.render:") and "\n" not in err


def test_mp4_needs_ffmpeg(tmp_path, monkeypatch):
    from snake_rl import render

    frame = np.zeros((10, 12, 3), np.uint8)
    monkeypatch.setattr(render, "ffmpeg_exe", lambda: None)
    with pytest.raises(render.UserError, match="MP4 needs ffmpeg"):
        render.write_video([frame], tmp_path / "a.mp4", 10)


@pytest.mark.skipif(__import__("snake_rl.render", fromlist=["ffmpeg_exe"]).ffmpeg_exe() is None, reason="no ffmpeg")
def test_mp4_when_ffmpeg_is_present(tmp_path):
    from snake_rl import render

    frames = [np.full((20, 30, 3), 40 * k, np.uint8) for k in range(5)]
    out = render.write_video(frames, tmp_path / "a.mp4", 10)
    assert out.stat().st_size > 100 and out.read_bytes()[4:8] == b"ftyp"


@pytest.fixture(scope="module")
def data_driven_run(tmp_path_factory):
    from snake_rl.training import train

    root = tmp_path_factory.mktemp("dd")
    db = tiny_pid_database(root / "db", 2)
    run = root / "run"
    train(compose([*TINY_DATA_DRIVEN, f"env.database={db}", "train.eval_at=[]"]), str(run))
    return run


def test_cli_writes_a_gif_of_closed_loop_tracking(data_driven_run, tmp_path, capsys):
    from snake_rl.render import main

    out = main([str(data_driven_run), "--out", str(tmp_path / "track.gif"), "--duration", "2"])
    frames = _gif_frames(out)
    assert len(frames) == 3  # samples at 0, 1, 2 s
    assert all(_not_blank(f) for f in frames) and not np.array_equal(frames[0], frames[-1])
    assert "3 frames" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main([str(data_driven_run), "--out", str(tmp_path / "x.gif"), "--trajectory", "no_such_path"])
    assert exc.value.code == 2 and "--trajectory" in capsys.readouterr().err


def test_cli_logs_the_video_to_wandb_for_a_wandb_run(tmp_path, monkeypatch):
    import glob

    from snake_rl.render import main
    from snake_rl.training import train

    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = tmp_path / "run"
    train(compose([*TINY, "env.max_steps=3", "logger=wandb", "train.episodes=2", "logger.artifact=false"]), str(run))
    main([str(run), "--out", str(tmp_path / "v.gif")])
    runs = glob.glob(str(run / "wandb" / "offline-run-*"))
    assert len(runs) == 2  # the training run and the render run
    assert glob.glob(str(run / "wandb" / "offline-run-*" / "files" / "media" / "videos" / "render" / "*.gif"))


def test_tracking_video_simulates_the_databases_robot(data_driven_run, tmp_path, monkeypatch):
    """The video runs the database's robot (robot_factory: its plant and plant_seed), not the nominal arm."""
    import snake_rl.render as render
    from snake_rl.data.loading import load_database
    from snake_rl.evaluation.tracking import robot_factory

    seen = {}
    real = render.closed_loop

    def spy(*args, **kw):
        seen["plant"] = kw.get("plant")
        return real(*args, **kw)

    monkeypatch.setattr(render, "closed_loop", spy)
    render.main([str(data_driven_run), "--out", str(tmp_path / "track.gif"), "--duration", "1"])
    run_db = data_driven_run.parent / "db"
    expected = robot_factory(load_database(run_db).meta["config"])(1)
    assert seen["plant"] is not None
    assert seen["plant"].config == expected.config
    torch.testing.assert_close(seen["plant"].dyn.lengths, expected.dyn.lengths)

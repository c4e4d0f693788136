"""The database build (Hydra config, real closed loops on a small arm), its report and its CLI.

Sizes are tiny: a 3-link arm (0.35 m links, so that the paper circle is reachable), 6 s at a
0.02 s control period, 1 s samples. The expected values come from the trajectory and dynamics
modules directly, not from the build's own code path.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf
from tensordict import TensorDict

from snake_rl.controllers.plant import Plant
from snake_rl.data import build as build_mod
from snake_rl.data import build_config, load_database, make_replay_buffer
from snake_rl.data import builder as builder_mod  # the simulation: build_database calls its functions
from snake_rl.data import storage as storage_mod
from snake_rl.data.database_report import write_report
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.trajectories import paper_circle
from snake_rl.trajectories.sets import make_trajectory_set
from tests.tiny import TINY_BUILD

CONF = Path(__file__).resolve().parents[1] / "conf"
#: a small build on the ideal plant (the tool's default robot is the realistic one)
SMALL = [*TINY_BUILD, "failures.max_tip_error=0.1"]


def compose_cfg(overrides):
    build_config.register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF)):
        return compose(config_name="data_build", overrides=list(overrides))


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    out = tmp_path_factory.mktemp("build") / "db"
    cfg = compose_cfg(
        SMALL
        + [
            f"out={out}",
            "n_trajectories=2",
            "duration=6",
            "samples_per_episode=3",
            "sensor_noise=0.001",
            "setpoint.noise=0.01",
            "setpoint.correlation=0.5",
            "seed=3",
        ]
    )
    return build_mod.build_database(cfg), cfg


def test_build_records_the_closed_loop(small_db):
    path, cfg = small_db
    db = load_database(path)
    assert db.n_trajectories == 3 and db.n_samples == 7 and db.n_dof == 6 and db.samples_per_episode == 3
    assert db.trajectory_names[0] == "paper_circle" and len(db.trajectory_names) == 3
    assert db.meta["config"]["controller"] == "pid" and db.meta["seed"] == 3
    s = db.samples
    t = s["t"][0].to(torch.float64)
    assert torch.equal(t, torch.arange(7, dtype=torch.float64))
    torch.testing.assert_close(s["x_des"][0].to(torch.float64), paper_circle().positions(t), atol=1e-6, rtol=0)
    dyn = SnakeDynamics(SnakeParams(n_links=3, link_length=0.35, link_mass=0.1))
    torch.testing.assert_close(
        dyn.tip_position(s["q"].to(torch.float64)), s["x_tip"].to(torch.float64), atol=1e-5, rtol=0
    )
    noise = (s["x_meas"] - s["x_tip"]).to(torch.float64)
    assert 0.0005 < float(noise.std()) < 0.002  # sensor_noise = 0.001 m
    # the circle is never perturbed; the varied trajectories are
    assert torch.equal(s["x_set"][0], s["x_des"][0])
    offsets = (s["x_set"][1:] - s["x_des"][1:]).norm(dim=-1)
    assert bool((offsets > 0).all()) and float(offsets.mean()) < 0.05
    # the PID tracks the unperturbed circle to well under a millimetre
    assert float((s["x_tip"][0] - s["x_des"][0]).norm(dim=-1).max()) < 1e-3
    tr = db.transitions
    torch.testing.assert_close(tr["next", "reward"], -(tr["action"] - tr["desired"]).norm(dim=-1, keepdim=True))
    torch.testing.assert_close(tr["action"].reshape(3, 6, 3), s["x_set"][:, :-1])
    assert db.meta["extra"]["build"]["perturbed_rows"] == [1, 2]
    rb = make_replay_buffer(db, batch_size=5, seed=0)
    assert rb.sample()["observation"].shape == (5, 3)


def test_report_numbers_and_figures(small_db, tmp_path):
    path, _ = small_db
    stats = write_report(path, tmp_path / "report")
    db = load_database(path)
    err = np.linalg.norm(
        db.samples["x_meas"][0].numpy().astype(np.float64) - db.samples["x_des"][0].numpy().astype(np.float64), axis=-1
    )
    rt = stats["report_trajectory"]
    assert rt["name"] == "paper_circle"
    assert rt["measured"]["mean_error"] == pytest.approx(err.mean(), rel=1e-9)
    assert rt["measured"]["error_var"] == pytest.approx(err.var(), rel=1e-6)
    assert rt["measured"]["mse"] == pytest.approx((err**2).mean(), rel=1e-9)
    saved = json.loads((tmp_path / "report" / "report.json").read_text())
    assert saved["report_trajectory"]["measured"]["mean_error"] == pytest.approx(err.mean(), rel=1e-9)
    assert "0.0119" in (tmp_path / "report" / "report.md").read_text()
    for name in ("fig9_circle_3d.png", "fig10_circle_xyz.png", "errors_by_trajectory.png"):
        data = (tmp_path / "report" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name


def test_build_refuses_overwrite_and_bad_config(small_db):
    path, cfg = small_db
    before = (path / "database.json").read_text()
    with pytest.raises(FileExistsError, match="overwrite=true"):
        build_mod.build_database(cfg)
    assert (path / "database.json").read_text() == before
    for override, match in (
        ("controller=foo", "controller must be one of"),
        ("duration=6.5", "multiple of sample_dt"),
        ("sample_dt=0.015", "multiple of control_dt"),
        ("setpoint.correlation=1.0", r"setpoint.correlation must be a finite number in \[0, 1\)"),
        ("n_trajectories=-1", "n_trajectories must be an integer >= 0"),
        ("failures.policy=keep", "failures.policy must be one of"),
        ("arm.n_links=0", "arm.n_links must be an integer >= 1"),
        ("plant.tracker_noise=-0.1", r"plant.tracker_noise must be a finite number >= 0"),
        ("plant.velocity=estimated", "plant.velocity must be one of"),
        ("plant=realistic plant.link_mass_error=1.5", r"plant.link_mass_error must be a finite number in \[0, 1\)"),
    ):
        with pytest.raises(ValueError, match=match):
            build_mod.validate_config(compose_cfg(SMALL + ["out=x", *override.split()]))
        with pytest.raises(ValueError, match=match):  # the same check on the Hydra-free path
            build_mod.validate_config(build_mod.default_config(SMALL + ["out=x", *override.split()]))
    # wrong types and unknown group options: refused by the schema at composition, naming the key
    for override, key in (
        ("plant.control_delay=0.5", "plant.control_delay"),
        ("plant=bogus", "plant/bogus"),
        ("duration=long", "duration"),
    ):
        with pytest.raises(Exception, match=key):
            compose_cfg(SMALL + ["out=x", override])
    with pytest.raises(build_mod.BuildConfigError, match=r"plant: no config 'bogus'.*ideal.*realistic"):
        build_mod.default_config(SMALL + ["out=x", "plant=bogus"])
    # keys appended with + (which Hydra lets through) are refused by the schema in validate_config
    for override, key in (
        ("+trajectories.bogus=1", "bogus"),
        ("+n_trajectorie=5", "n_trajectorie"),
        ("+setpoint.sigma=0.1", "sigma"),
        ("+arm.colour=red", "colour"),
        ("+plant.gear_ratio=100", "gear_ratio"),
    ):
        with pytest.raises(build_mod.BuildConfigError, match=key):
            build_mod.validate_config(compose_cfg(SMALL + ["out=x", override]))
    for bad, key in (
        ({"n_trajectorie": 5}, "n_trajectorie"),
        ({"plant": {"gear_ratio": 100}}, "gear_ratio"),
        ({"setpoint": {"sigma": 0.1}}, "sigma"),
    ):
        with pytest.raises(build_mod.BuildConfigError, match=key):
            build_mod.validate_config({**build_mod.default_config(SMALL + ["out=x"]), **bad})
    # the Hydra-free config helper gives what Hydra composes
    for extra in ([], ["plant=realistic", "plant_seed=4", "plant.control_delay=2"]):
        composed = OmegaConf.to_container(compose_cfg(SMALL + ["out=x", *extra]), resolve=True)
        assert build_mod.default_config(SMALL + ["out=x", *extra]) == composed


def test_interrupted_build_leaves_no_target(small_db, tmp_path, monkeypatch):
    path, cfg = small_db
    db = load_database(path)
    samples = db.samples.select(*build_mod.RECORDED).clone()
    monkeypatch.setattr(builder_mod, "simulate", lambda c: (samples, db.trajectory_names, [{}] * 3, {}))

    def boom(p):
        raise RuntimeError("injected mid-build failure")

    monkeypatch.setattr(storage_mod, "sha256_file", boom)
    out = tmp_path / "db"
    with pytest.raises(RuntimeError, match="injected"):
        build_mod.build_database(compose_cfg(SMALL + [f"out={out}", "n_trajectories=2", "duration=6"]))
    assert list(tmp_path.iterdir()) == []


def test_trajectory_set_is_seeded():
    _, names_a, params_a = make_trajectory_set(6, reach=1.0, duration=100.0, seed=1)
    _, names_b, params_b = make_trajectory_set(6, reach=1.0, duration=100.0, seed=1)
    _, _, params_c = make_trajectory_set(6, reach=1.0, duration=100.0, seed=2)
    assert names_a == names_b and params_a == params_b and params_a != params_c
    assert names_a[0] == "paper_circle" and len(names_a) == 7


def test_fwa_bpnn_pid_build(tmp_path):
    pytest.importorskip("snake_rl.controllers.tuning")
    out = tmp_path / "db"
    cfg = compose_cfg(
        [o for o in SMALL if not o.startswith("controller=")]
        + [
            f"out={out}",
            "n_trajectories=0",
            "duration=2",
            "controller=fwa_bpnn_pid",
            "+controller_params.max_evals=4",
            "+controller_params.duration=0.2",
            "+controller_params.n_fireworks=2",
            "+controller_params.n_sparks=2",
        ]
    )
    assert cfg.controller == "fwa_bpnn_pid"
    db = load_database(build_mod.build_database(cfg))
    assert db.meta["config"]["controller"] == "fwa_bpnn_pid" and db.trajectory_names == ["paper_circle"]
    assert "fwa" in db.meta["extra"]["build"]["controller"]
    assert bool(torch.isfinite(db.samples["q"]).all())


def test_hydra_entry_point_subprocess(tmp_path):
    out = tmp_path / "db"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [
        sys.executable,
        "-m",
        "snake_rl.data.build",
        f"out={out}",
        "n_trajectories=1",
        "duration=2",
        f"hydra.run.dir={tmp_path / 'hydra'}",
        *SMALL,
        "plant=realistic",
        "plant_seed=2",
    ]  # as build_overrides pass it
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"wrote {out}" in res.stdout
    db = load_database(out)
    assert db.n_trajectories == 2 and db.n_samples == 3 and db.meta["config"]["duration"] == 2.0
    assert db.trajectory_names == ["paper_circle", "random_spline"]
    assert db.meta["config"]["plant"]["name"] == "realistic" and db.meta["config"]["plant_seed"] == 2


def test_realistic_plant_build_stores_what_rebuilds_the_robot(tmp_path):
    from snake_rl.controllers.plant import PlantConfig

    cfg = compose_cfg(
        SMALL + [f"out={tmp_path / 'db'}", "n_trajectories=1", "duration=2", "plant=realistic", "plant_seed=7"]
    )
    db = load_database(build_mod.build_database(cfg))
    meta = db.meta["config"]
    assert PlantConfig(**meta["plant"]) == PlantConfig() and meta["plant_seed"] == 7
    rebuilt = build_mod.make_plant(meta)
    other = build_mod.make_plant({**meta, "plant_seed": 8})
    assert rebuilt.true_parameters() == build_mod.make_plant(build_mod.validate_config(cfg)).true_parameters()
    assert rebuilt.true_parameters() != other.true_parameters()
    assert "true_parameters" not in json.dumps(db.meta)  # the truth is rebuilt, never stored beside the data
    s = db.samples
    nominal = SnakeDynamics(SnakeParams(n_links=3, link_length=0.35, link_mass=0.1))
    # the recorded joint angles are encoder readings: the nominal FK of them misses the true tip by millimetres
    gap = (nominal.tip_position(s["q"].to(torch.float64)) - s["x_tip"].to(torch.float64)).norm(dim=-1)
    assert float(gap.mean()) > 1e-3
    counts = s["q"].to(torch.float64) / PlantConfig().encoder_resolution
    assert float((counts - counts.round()).abs().max()) < 0.05  # quantised (float32 storage)


class _FlakyDynamics(SnakeDynamics):
    """Row 1's state turns NaN after 20 steps (a diverging closed loop)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.calls = 0

    def step(self, q, qd, tau, dt):
        q, qd = super().step(q, qd, tau, dt)
        self.calls += 1
        if self.calls > 20 and q.shape[0] == 3:  # the full batch; once flagged, row 1 is no longer stepped
            q = q.clone()
            q[1] = float("nan")
        return q, qd


class _RaisingDynamics(SnakeDynamics):
    """After 20 steps, a batch holding row 1 (recognised by its start posture) raises, as a Cholesky failure would."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.calls, self.marker = 0, None

    def step(self, q, qd, tau, dt):
        self.calls += 1
        if self.marker is None:
            self.marker = q[1].clone()
        if self.calls > 20 and bool((q - self.marker).abs().amax(-1).lt(0.05).any()):
            raise RuntimeError("linalg.cholesky: The factorization could not be completed")
        return super().step(q, qd, tau, dt)


def test_a_raising_row_is_isolated(tmp_path, monkeypatch):
    monkeypatch.setattr(builder_mod, "make_plant", lambda c: Plant.around(_RaisingDynamics(SnakeParams(**c["arm"]))))
    with pytest.warns(UserWarning, match="dropped 1 failed closed loop"):
        path = build_mod.build_database(
            compose_cfg(SMALL + ["n_trajectories=2", "duration=2", f"out={tmp_path / 'db'}"])
        )
    db = load_database(path)
    assert [f["drawn_index"] for f in db.meta["extra"]["build"]["failed"]] == [1]
    assert db.n_trajectories == 2


def test_failed_rows_are_dropped_and_listed(tmp_path, monkeypatch):
    monkeypatch.setattr(builder_mod, "make_plant", lambda c: Plant.around(_FlakyDynamics(SnakeParams(**c["arm"]))))
    base = SMALL + ["n_trajectories=2", "duration=2"]
    with pytest.raises(FloatingPointError, match="failures.policy=error"):
        build_mod.build_database(compose_cfg(base + [f"out={tmp_path / 'a'}", "failures.policy=error"]))
    assert not (tmp_path / "a").exists()
    with pytest.warns(UserWarning, match="dropped 1 failed closed loop"):
        path = build_mod.build_database(compose_cfg(base + [f"out={tmp_path / 'b'}"]))
    db = load_database(path)
    drawn = make_trajectory_set(2, reach=1.05, duration=2.0, seed=0)[1]
    assert db.n_trajectories == 2 and db.trajectory_names == [drawn[0], drawn[2]]
    failed = db.meta["extra"]["build"]["failed"]
    assert [f["drawn_index"] for f in failed] == [1] and "non-finite state at t = 0.4" in failed[0]["reason"]
    assert db.meta["extra"]["build"]["drawn_index"] == [0, 2]
    assert bool(torch.isfinite(db.samples["q"]).all())
    stats = write_report(path, tmp_path / "report", plots=False)
    assert [f["drawn_index"] for f in stats["failed"]] == [1]
    assert "drawn trajectory 1" in (tmp_path / "report" / "report.md").read_text()


def test_tip_error_limit_marks_failures():
    td = TensorDict({k: torch.zeros(3, 4, 3) for k in ("x_tip", "x_des")}, batch_size=[3, 4])
    for k in build_mod.RECORDED:
        if k not in td.keys():
            td.set(k, torch.zeros(3, 4) if k == "t" else torch.zeros(3, 4, 3))
    td["x_tip"][2, 3, 0] = 0.2
    td["torque"][0, 1, 0] = float("inf")
    guard = build_mod.GuardedDynamics(None, 3)
    fails = build_mod.failed_rows(td, guard, max_tip_error=0.1)
    assert sorted(fails) == [0, 2] and "tip error 0.2" in fails[2] and "non-finite" in fails[0]
    assert sorted(build_mod.failed_rows(td, guard, max_tip_error=None)) == [0]


def test_the_backends_build_the_same_database_and_a_bad_backend_is_refused(tmp_path):
    """``backend=compiled`` (the default on the CPU) and ``backend=torch`` simulate the same closed
    loops to round-off; an unknown backend is refused naming the field and the choices."""
    base = ["n_trajectories=1", "duration=2", "plant=realistic", "controller=pid", "progress=false"]
    out = {}
    for b in ("compiled", "torch"):
        td, names, _, _ = build_mod.simulate(build_mod.default_config(base + [f"out={tmp_path / b}", f"backend={b}"]))
        out[b] = td
    for key in ("x_tip", "q", "torque"):
        diff = float((out["compiled"][key].double() - out["torch"][key].double()).abs().max())
        assert diff < 1e-6, (key, diff)  # stored as float32
    with pytest.raises(build_config.BuildConfigError, match="backend.*auto"):
        build_mod.validate_config(build_mod.default_config(base + [f"out={tmp_path / 'x'}", "backend=fast"]))

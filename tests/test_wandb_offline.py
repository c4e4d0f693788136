"""wandb offline dashboards: tiny trainings with logger=wandb, read back from the offline run files.

wandb 0.31 ships no Python reader of its ``.wandb`` transaction log (``wandb sync --view`` and
``wandb.sdk.internal.datastore`` are gone), so :func:`records` reads the file's LevelDB-style log
blocks and parses each record with wandb's own protobuf, ``wandb.proto.wandb_internal_pb2.Record``.
"""

import glob
import json
import struct
import time

import pytest
import yaml
from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig

from snake_rl.config import CONF_DIR, compose, register_configs, to_container
from snake_rl.training import train
from snake_rl.training.logging import group_name, hydra_job, run_group, run_job_type
from tests.tiny import TINY_ARM

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TINY = TINY_ARM
BLOCK, HEADER = 32 * 1024, 7  # the log's block size and per-chunk header (crc32 u32, length u16, type u8)
FULL, FIRST, LAST = 1, 2, 4


def records(path):
    """The ``Record`` protos of a ``run-<id>.wandb`` file, in order."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = open(path, "rb").read()
    assert data[:4] == b":W&B", f"{path} is not a wandb transaction log"
    pos, buf, out = 7, b"", []  # a 7-byte file header: ":W&B", magic u16, version u8
    while pos + HEADER <= len(data):
        left = BLOCK - pos % BLOCK
        if left < HEADER:  # block trailer padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + HEADER])
        if kind == 0 and length == 0:  # zero padding up to the next block
            pos += left
            continue
        if pos + HEADER + length > len(data):  # a chunk still being written
            break
        chunk = data[pos + HEADER : pos + HEADER + length]
        pos += HEADER + length
        buf = chunk if kind in (FULL, FIRST) else buf + chunk
        if kind in (FULL, LAST):
            rec = pb.Record()
            rec.ParseFromString(buf)
            out.append(rec)
    return out


def finished_records(path, timeout: float = 60.0):
    """:func:`records` once the run's ``exit`` record is in: ``finish()`` returns before
    wandb-core's writer has flushed the offline log (seen: a 7-byte file just after it)."""
    deadline = time.time() + timeout
    while True:
        recs = records(path)
        if any(r.WhichOneof("record_type") == "exit" for r in recs) or time.time() > deadline:
            return recs
        time.sleep(0.2)


def _by_type(recs, kind):
    return [getattr(r, kind) for r in recs if r.WhichOneof("record_type") == kind]


def _history_keys(recs):
    return [
        {"/".join(item.nested_key) or item.key: item.value_json for item in h.item} for h in _by_type(recs, "history")
    ]


@pytest.fixture
def wandb_offline(monkeypatch):
    """wandb as a user has it: no WANDB_MODE (CI sets disabled), a (fake) API key, no network."""
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_API_KEY", "0123456789abcdef0123456789abcdef01234567")
    monkeypatch.setenv("WANDB_SILENT", "true")


@pytest.fixture
def sweep_job(tmp_path):
    """A Hydra multirun job's HydraConfig (what each job of a sweep sees) with its sweep dir."""
    register_configs()
    GlobalHydra.instance().clear()
    sweep = tmp_path / "multirun" / "2026-01-02" / "03-04-05"
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        cfg = hydra_compose(
            config_name="config",
            return_hydra_config=True,
            overrides=["hydra.mode=MULTIRUN", f"hydra.sweep.dir={sweep}", "run_name=tiny"],
        )
    HydraConfig.instance().set_config(cfg)
    yield sweep
    HydraConfig.instance().cfg = None
    GlobalHydra.instance().clear()


def _run_file(run_dir):
    files = glob.glob(str(run_dir / "wandb" / "offline-run-*" / "run-*.wandb"))
    assert len(files) == 1, files
    return files[0]


def test_sweep_runs_share_a_group_with_step_metric_images_and_artifact(tmp_path, wandb_offline, sweep_job, capsys):
    import wandb

    assert hydra_job()["multirun"]
    dirs = []
    for seed in (0, 1):  # two jobs of one sweep
        run_dir = sweep_job / str(seed)
        cfg = compose(
            [
                "+experiment=model_based",
                *TINY,
                "logger=wandb",
                "run_name=tiny",
                f"seed={seed}",
                "train.episodes=4",
                "train.eval_at=[0,2]",
            ]
        )
        tic = time.time()
        train(cfg, str(run_dir))
        assert time.time() - tic < 90  # the fake key made no network wait (wandb's retry lasts ~100 s)
        assert wandb.run is None  # finished
        dirs.append(run_dir)
    group = group_name("tiny", sweep_job)
    assert group == "tiny-2026-01-02_03-04-05"
    for seed, run_dir in enumerate(dirs):
        recs = finished_records(_run_file(run_dir))
        (run,) = _by_type(recs, "run")
        assert run.run_group == group and run.job_type == "train"
        config = {u.key: json.loads(u.value_json) for u in run.config.update}
        assert config["seed"] == seed and config["train.episodes"] == 4 and config["env.kind"] == "snake_arm"
        assert "ablation" in config  # a column, None outside an ablation sweep
        metrics = _by_type(recs, "metric")
        assert any(m.name == "episode" for m in metrics)
        steps = {m.glob_name: m.step_metric for m in metrics if m.glob_name}
        assert steps == {"train/*": "episode", "eval/*": "episode", "figures/*": "episode"}
        rows = _history_keys(recs)
        train_rows = [r for r in rows if "train/episode_reward" in r]
        assert [json.loads(r["episode"]) for r in train_rows] == [1, 2, 3, 4]  # one call per episode
        eval_rows = [r for r in rows if "eval/eval_reward" in r]
        assert [json.loads(r["episode"]) for r in eval_rows] == [0, 2, 4]  # eval_at + final, one call each
        assert all(set(r) & {"train/episode_reward"} == set() for r in eval_rows)
        # the figures as images at the evaluations after the first episodes (training curves, eval)
        assert json.loads(eval_rows[-1]["figures/training_curves/_type"]) == "image-file"
        assert json.loads(eval_rows[-1]["figures/eval/_type"]) == "image-file"
        (art,) = [a for a in _by_type(recs, "artifact") if a.type == "model"]
        assert {c.path for c in art.manifest.contents} >= {"checkpoints/last.pt", "summary.json"}
        s = json.loads((run_dir / "summary.json").read_text())
        assert s["logger"]["group"] == group and s["logger"]["mode"] == "offline"
    out = capsys.readouterr().out
    assert "final greedy score  eval_reward" in out and "pd_gravity" in out and "wandb sync" in out


def test_report_wandb_logs_tables_in_the_sweep_group(tmp_path, wandb_offline):
    from snake_rl.cli import paper_tables as report
    from tests.dataset_db import write_synthetic_database

    db = write_synthetic_database(tmp_path / "db", n_traj=3, n_samples=21, samples_per_episode=10)
    sweep = tmp_path / "multirun" / "2026-01-02" / "03-04-05"
    for i, group in enumerate(("original", "group1")):
        run_dir = sweep / str(i)
        samples = 20 if group == "original" else 10
        cfg = compose(
            [
                "+experiment=data_driven",
                f"env.database={db}",
                "env.heldout_trajectories=[-1]",
                f"env.samples_per_episode={samples}",
                "train.episodes=2",
                "train.num_envs=2",
                "train.updates_per_batch=2",
                "train.warmup_frames=4",
                "agent.batch_size=4",
                "train.eval_at=[2]",
                "train.checkpoint_every=0",
                "train.progress=false",
                "train.plots=false",
                "logger=wandb",
                "run_name=ablation_layers",
                f"logger.job_type={group}",
                f"logger.group={group_name('ablation_layers', sweep)}",
            ]
        )
        train(cfg, str(run_dir))
        (run_dir / ".hydra").mkdir()  # what Hydra writes, with the ablation group the report reads
        (run_dir / ".hydra" / "config.yaml").write_text(yaml.safe_dump({**to_container(cfg), "ablation": group}))
    report.main([str(sweep), "--wandb"])
    files = glob.glob(str(sweep / "wandb" / "offline-run-*" / "run-*.wandb"))
    assert len(files) == 1
    recs = finished_records(files[0])
    (run,) = _by_type(recs, "run")
    assert run.run_group == "ablation_layers-2026-01-02_03-04-05" and run.job_type == "report"
    tables = {
        k.split("/")[0]
        for r in _history_keys(recs)
        for k in r
        if k.endswith("/_type") and json.loads(r[k]) == "table-file"
    }
    assert {"table2", "table3"} <= tables


def test_wandb_disabled_in_the_environment_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "disabled")
    cfg = compose([*TINY, "logger=wandb", "train.episodes=2", "train.eval_at=[]", "train.plots=false"])
    s = train(cfg, str(tmp_path))
    assert s["logger"]["mode"] == "disabled"
    assert not glob.glob(str(tmp_path / "wandb" / "offline-run-*" / "*.wandb"))


def test_job_type_is_the_ablation_group_of_the_sweep(tmp_path):
    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        cfg = hydra_compose(
            config_name="config",
            return_hydra_config=True,
            overrides=[
                "+experiment=ablation_layers",
                "ablation=group2",
                f"hydra.sweep.dir={tmp_path}/ablation_layers/2026-05-06/07-08-09",
            ],
        )
    HydraConfig.instance().set_config(cfg)
    try:
        job = hydra_job()
        assert job["multirun"] and job["choices"]["ablation"] == "group2"
        plain = compose(["+experiment=ablation_layers", "ablation=group2"])
        assert run_job_type(plain, job) == "group2"
        assert run_group(plain, str(tmp_path / "x"), job) == "ablation_layers-2026-05-06_07-08-09"
    finally:
        HydraConfig.instance().cfg = None
        GlobalHydra.instance().clear()
    assert hydra_job() is None
    plain = compose(["logger.job_type=custom", "logger.group=g"])
    assert run_job_type(plain, None) == "custom" and run_group(plain, "/x/y", None) == "g"
    assert run_job_type(compose([]), None) == "train"

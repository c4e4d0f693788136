"""python -m snake_rl.export and snake_rl.deploy.Policy: the exported policy gives the checkpoint
actor's actions (1e-6) for a model-based and a data-driven run, in TorchScript and ONNX, loads
without torchrl / Hydra, and the CLI's errors are one line with exit code 2."""

import importlib.util
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from snake_rl import deploy, export
from snake_rl.config import CONF_DIR, compose
from snake_rl.training import checkpoint as ckpt
from snake_rl.training import train
from tests.dataset_db import write_synthetic_database
from tests.tiny import TINY_MODEL_BASED

pytestmark = pytest.mark.usefixtures("one_torch_thread")

REPO = os.path.dirname(CONF_DIR)
HAS_ONNX = all(importlib.util.find_spec(m) is not None for m in ("onnx", "onnxscript", "onnxruntime"))
FORMATS = ["torchscript", pytest.param("onnx", marks=pytest.mark.skipif(not HAS_ONNX, reason="pip install .[deploy]"))]
MODEL_BASED = TINY_MODEL_BASED
DATA_DRIVEN = [
    "+experiment=data_driven",
    "env.samples_per_episode=5",
    "env.heldout_trajectories=[-1]",
    "train.episodes=2",
    "train.num_envs=2",
    "train.eval_at=[]",
    "train.updates_per_batch=2",
    "train.warmup_frames=4",
    "agent.batch_size=4",
    "train.checkpoint_every=0",
    "train.progress=false",
    "train.plots=false",
    "network.critic_obs_layers=[16,24]",
    "network.critic_action_layer=24",
    "network.actor_layers=[16,24]",
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    train(compose(MODEL_BASED), str(root / "model_based"))
    db = write_synthetic_database(root / "db", n_traj=3, n_samples=21, samples_per_episode=5)
    train(compose(DATA_DRIVEN + [f"env.database={db}"]), str(root / "data_driven"))
    return {"model_based": root / "model_based", "data_driven": root / "data_driven"}


def _actor_actions(run_dir, obs, which="last"):
    from snake_rl.evaluation.__main__ import load_actor

    actor = load_actor(run_dir, which)[0]
    with torch.no_grad():
        return actor(TensorDict({"observation": torch.from_numpy(obs)}, [obs.shape[0]])).get("action").numpy()


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("kind, obs_dim, action_dim", [("model_based", 8, 4), ("data_driven", 3, 3)])
def test_exported_policy_gives_the_checkpoint_actions(runs, tmp_path, fmt, kind, obs_dim, action_dim):
    out = export.export(runs[kind], fmt, out=tmp_path / "policy")
    policy = deploy.Policy(out)
    assert (policy.obs_dim, policy.action_dim, policy.format) == (obs_dim, action_dim, fmt)
    obs = np.random.default_rng(1).normal(size=(100, obs_dim)).astype(np.float32) * 2  # some saturate the tanh
    ref = _actor_actions(runs[kind], obs)
    got = policy(obs)
    assert got.shape == (100, action_dim) and np.abs(got - ref).max() <= 1e-6
    assert np.abs(policy(obs[3]) - ref[3]).max() <= 1e-6 and policy(obs[3]).shape == (action_dim,)
    assert np.abs(policy(obs.astype(np.float64)) - ref).max() <= 1e-6  # cast to the model's dtype
    assert deploy.Policy(out / export.MODEL_FILES[fmt]).format == fmt  # the model file itself
    assert sorted(os.listdir(tmp_path)) == ["policy"]  # no temporary folder left


def test_layout_json_describes_observation_action_and_source(runs, tmp_path):
    out = export.export(runs["model_based"], "torchscript", which="best", out=tmp_path / "p")
    info = json.loads((out / "policy.json").read_text())
    assert [(f["name"], f["size"], f["unit"]) for f in info["observation"]["fields"]] == [
        ("q", 4, "rad"),
        ("qd", 4, "rad/s"),
    ]
    assert info["observation"]["fields"][0]["components"] == ["alpha_1", "beta_1", "alpha_2", "beta_2"]
    act = info["action"]
    assert (act["name"], act["unit"], act["low"], act["high"]) == ("tau", "N m", [-0.5] * 4, [0.5] * 4)
    src = info["source"]
    best = torch.load(runs["model_based"] / "checkpoints" / "best.pt", weights_only=True)
    assert (src["checkpoint"], src["episode"], src["env_kind"], src["agent"]) == (
        "best",
        best["episode"],
        "snake_arm",
        "td3",  # +experiment=model_based's learner
    )
    assert info["format"] == "torchscript" and info["file"] == "policy.pt" and info["dtype"] == "float32"
    dd = json.loads((export.export(runs["data_driven"], "torchscript", out=tmp_path / "d") / "policy.json").read_text())
    assert [f["name"] for f in dd["observation"]["fields"]] == ["tip_measured"] and dd["action"]["unit"] == "m"
    low, high = np.array(dd["action"]["low"]), np.array(dd["action"]["high"])
    obs = np.random.default_rng(2).normal(size=(50, 3)).astype(np.float32) * 5
    act = deploy.Policy(tmp_path / "d")(obs)
    assert (act >= low - 1e-6).all() and (act <= high + 1e-6).all()  # the tanh map onto the workspace box


@pytest.mark.parametrize("fmt", FORMATS)
def test_policy_loads_without_torchrl_or_hydra(runs, tmp_path, fmt):
    out = export.export(runs["model_based"], fmt, out=tmp_path / "p")
    code = (
        f"import sys, numpy as np\nfrom snake_rl.deploy import Policy\np = Policy({str(out)!r})\n"
        "a = p(np.zeros(p.obs_dim, dtype=np.float32))\nassert a.shape == (p.action_dim,)\n"
        "print(sorted(m for m in ('torchrl', 'tensordict', 'hydra', 'omegaconf', 'torch') if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split("\n")[-2] == ("['torch']" if fmt == "torchscript" else "[]")


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "snake_rl.export", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_errors_are_one_line_with_exit_code_2(runs, tmp_path, capsys):
    proc = _cli(tmp_path / "no_run", "--format", "torchscript")  # the real CLI: exit code, no traceback
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: run directory {tmp_path / 'no_run'} does not exist (pass the folder of a training run)"
    ]
    (tmp_path / "empty").mkdir()
    assert export.main([str(tmp_path / "empty"), "--format", "torchscript", "--checkpoint", "best"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tmp_path / 'empty' / 'checkpoints' / 'best.pt'}: no such file" in err[0]
    with pytest.raises(SystemExit) as exc:
        export.main([str(runs["model_based"]), "--format", "tflite"])
    assert exc.value.code == 2 and "invalid choice: 'tflite'" in capsys.readouterr().err
    with pytest.raises(export.ExportError, match="--format must be one of"):
        export.export(runs["model_based"], "tflite")
    with pytest.raises(export.ExportError, match="does not exist"):
        export.main([str(tmp_path / "no_run"), "--format", "torchscript", "--debug"])  # --debug: the exception


def test_existing_export_is_kept_unless_force(runs, tmp_path, capsys):
    out = tmp_path / "p"
    assert export.main([str(runs["model_based"]), "--format", "torchscript", "--out", str(out)]) == 0
    before = (out / "policy.pt").read_bytes()
    (out / "mine.txt").write_text("keep")
    assert export.main([str(runs["model_based"]), "--format", "torchscript", "--out", str(out)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err and (out / "mine.txt").exists()
    assert (
        export.main(
            [str(runs["model_based"]), "--format", "torchscript", "--out", str(out), "--force", "--checkpoint", "best"]
        )
        == 0
    )
    assert (
        not (out / "mine.txt").exists()
        and json.loads((out / "policy.json").read_text())["source"]["checkpoint"] == "best"
    )
    # same architecture (parameter names and shapes), a fresh file
    shapes = lambda m: [(k, tuple(v.shape)) for k, v in m.state_dict().items()]  # noqa: E731
    assert shapes(torch.jit.load(io.BytesIO(before))) == shapes(torch.jit.load(str(out / "policy.pt")))


def test_failed_verification_writes_nothing(runs, tmp_path, monkeypatch):
    out = tmp_path / "p"
    export.export(runs["model_based"], "torchscript", out=out)
    before = (out / "policy.json").read_text()
    monkeypatch.setattr(export, "VERIFY_ATOL", -1.0)  # no export can pass
    with pytest.raises(export.ExportError, match="differs from the checkpoint's actor"):
        export.export(runs["model_based"], "torchscript", which="best", out=out, force=True)
    assert (out / "policy.json").read_text() == before and sorted(os.listdir(tmp_path)) == ["p"]


class Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_export_and_policy_refuse_pickle_payloads(runs, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(runs["model_based"], run)
    marker = tmp_path / "payload_ran"
    for name in ("last.pt", "best.pt"):
        good = torch.load(run / "checkpoints" / name, weights_only=True)
        torch.save({**good, "agent": Payload(marker)}, run / "checkpoints" / name)
    proc = _cli(run, "--format", "torchscript")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "last.pt: contains objects other than tensors and plain data and was refused" in proc.stderr
    with pytest.raises(ckpt.CheckpointError, match="best.pt: contains objects other than tensors"):
        export.export(run, "onnx", which="best")
    out = export.export(runs["model_based"], "torchscript", out=tmp_path / "p")
    torch.save({"policy": Payload(marker)}, out / "policy.pt")  # a pickle where the TorchScript file was
    with pytest.raises(deploy.DeployError, match="policy.pt: not a TorchScript policy"):
        deploy.Policy(out)
    assert not marker.exists()


def test_policy_errors_name_the_problem(runs, tmp_path):
    out = export.export(runs["model_based"], "torchscript", out=tmp_path / "p")
    policy = deploy.Policy(out)
    with pytest.raises(deploy.DeployError, match=r"observation has shape \(5,\); this policy takes \(8,\) or \(B, 8\)"):
        policy(np.zeros(5))
    with pytest.raises(deploy.DeployError, match=r"shape \(2, 2, 8\)"):
        policy(np.zeros((2, 2, 8)))
    with pytest.raises(deploy.DeployError, match="no such file or folder"):
        deploy.Policy(tmp_path / "nothing")
    with pytest.raises(deploy.DeployError, match="threads must be >= 1"):
        deploy.Policy(out, threads=0)
    info = json.loads((out / "policy.json").read_text())
    (out / "policy.json").write_text(json.dumps({**info, "layout_version": 99}))
    with pytest.raises(deploy.DeployError, match="layout_version 99, this snake_rl reads 1"):
        deploy.Policy(out)
    (out / "policy.json").unlink()
    with pytest.raises(deploy.DeployError, match="policy.json: no such file"):
        deploy.Policy(out / "policy.pt")

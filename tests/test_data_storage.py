"""Storage, validation, replay buffer and exports of the trajectory database, on small synthetic samples.

The expected values are computed here from the raw samples with plain indexing, independently of
``snake_rl.data.schema.make_transitions``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import MemoryMappedTensor, TensorDict

from snake_rl.data import DatabaseError, load_database, make_replay_buffer, write_database
from snake_rl.data import storage as storage_mod
from snake_rl.data.export import export_d4rl, export_minari, load_d4rl

N_TRAJ, T, N_DOF, SPE = 3, 11, 4, 4  # 10 transitions per trajectory: episodes of 4, 4, 2


def synthetic_samples(n_traj=N_TRAJ, n_samples=T, n_dof=N_DOF, dtype=torch.float32, seed=0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)

    def r(*shape):
        return torch.randn(*shape, generator=g, dtype=torch.float64).to(dtype)

    return TensorDict(
        {
            "t": torch.arange(n_samples, dtype=dtype).expand(n_traj, n_samples).clone(),
            "x_des": r(n_traj, n_samples, 3),
            "x_meas": r(n_traj, n_samples, 3),
            "x_set": r(n_traj, n_samples, 3),
            "x_tip": r(n_traj, n_samples, 3),
            "q": r(n_traj, n_samples, n_dof),
            "q_ref": r(n_traj, n_samples, n_dof),
            "qd": r(n_traj, n_samples, n_dof),
            "torque": r(n_traj, n_samples, n_dof),
        },
        batch_size=[n_traj, n_samples],
    )


def write(path, samples=None, **kw):
    samples = synthetic_samples() if samples is None else samples
    kw.setdefault("samples_per_episode", SPE)
    return write_database(
        samples,
        path,
        sample_dt=1.0,
        trajectory_names=[f"traj{i}" for i in range(samples.shape[0])],
        config={"controller": "synthetic"},
        seed=7,
        **kw,
    )


@pytest.fixture()
def built(tmp_path):
    samples = synthetic_samples()
    return write(tmp_path / "db", samples), samples


def test_round_trip_values_metadata_and_checksums(built):
    path, samples = built
    db = load_database(path)
    assert db.n_trajectories == N_TRAJ and db.n_samples == T and db.n_dof == N_DOF and db.samples_per_episode == SPE
    for key in ("t", "x_des", "x_meas", "x_set", "x_tip", "q", "qd", "q_ref", "torque"):
        assert torch.equal(db.samples.get(key), samples.get(key)), key
        assert isinstance(db.samples.get(key), MemoryMappedTensor)
    meta = json.loads((path / "database.json").read_text())
    assert meta["seed"] == 7 and meta["config"] == {"controller": "synthetic"}
    assert (
        meta["versions"]["torch"] == torch.__version__.split("+")[0] or meta["versions"]["torch"] == torch.__version__
    )
    entry = meta["arrays"]["samples/x_meas"]
    assert entry["shape"] == [N_TRAJ, T, 3] and entry["dtype"] == "float32"
    assert entry["sha256"] == hashlib.sha256((path / entry["file"]).read_bytes()).hexdigest()
    # transitions, from the raw samples
    tr = db.transitions
    assert tr.batch_size == torch.Size([N_TRAJ * (T - 1)])
    for i in range(N_TRAJ):
        for k in range(T - 1):
            n = i * (T - 1) + k
            assert torch.equal(tr["observation"][n], samples["x_meas"][i, k])
            assert torch.equal(tr["next", "observation"][n], samples["x_meas"][i, k + 1])
            assert torch.equal(tr["action"][n], samples["x_set"][i, k])
            assert torch.equal(tr["desired"][n], samples["x_des"][i, k])
            err = float(np.linalg.norm(samples["x_set"][i, k].numpy() - samples["x_des"][i, k].numpy()))
            assert float(tr["next", "reward"][n]) == pytest.approx(-err, rel=1e-6)
            assert int(tr["trajectory_id"][n]) == i and int(tr["sample_index"][n]) == k
            assert bool(tr["next", "done"][n]) == (k in (3, 7, 9))  # episodes [0..3], [4..7], [8, 9]
            assert int(tr["episode_id"][n]) == i * 3 + min(k // SPE, 2)
    assert not bool(tr["next", "terminated"].any())
    assert torch.equal(tr["next", "truncated"], tr["next", "done"])


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    calls = {"n": 0}
    real = storage_mod.sha256_file

    def failing(p):  # fails after some arrays are on disk
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt("injected interruption")
        return real(p)

    monkeypatch.setattr(storage_mod, "sha256_file", failing)
    with pytest.raises(KeyboardInterrupt):
        write(tmp_path / "db")
    assert calls["n"] == 3
    assert list(tmp_path.iterdir()) == []  # no target, no temporary directory


def test_interrupted_overwrite_keeps_old_database(tmp_path, monkeypatch):
    old = synthetic_samples(seed=1)
    path = write(tmp_path / "db", old)

    def failing(p):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(storage_mod, "sha256_file", failing)
    with pytest.raises(RuntimeError, match="injected"):
        write(path, synthetic_samples(seed=2), overwrite=True)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db"]
    assert torch.equal(load_database(path).samples["x_meas"], old["x_meas"])


def test_killed_write_leaves_no_complete_looking_directory(tmp_path, monkeypatch):
    # a killed process runs no cleanup: emulate by making rmtree a no-op and failing before the rename
    monkeypatch.setattr(storage_mod.shutil, "rmtree", lambda *a, **k: None)
    monkeypatch.setattr(storage_mod, "_commit", lambda *a: (_ for _ in ()).throw(SystemExit("killed")))
    with pytest.raises(SystemExit):
        write(tmp_path / "db")
    left = list(tmp_path.iterdir())
    assert not (tmp_path / "db").exists()
    assert len(left) == 1 and left[0].name.startswith(".db.tmp-")  # hidden, never the target name
    with pytest.raises(DatabaseError) as err:
        load_database(tmp_path / "db")
    assert err.value.check == "missing_file"


def test_refuses_to_overwrite_and_replaces_with_overwrite(tmp_path):
    path = write(tmp_path / "db", synthetic_samples(seed=1))
    before = (path / "database.json").read_text()
    with pytest.raises(FileExistsError, match="overwrite=true"):
        write(path, synthetic_samples(seed=2))
    assert (path / "database.json").read_text() == before
    new = synthetic_samples(seed=2)
    write(path, new, overwrite=True)
    assert torch.equal(load_database(path).samples["x_meas"], new["x_meas"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db"]
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a database"):
        write(foreign, overwrite=True)
    assert (foreign / "notes.txt").read_text() == "keep me"


def _meta(path):
    return json.loads((path / "database.json").read_text())


def test_corrupted_array_fails_checksum(built):
    path, _ = built
    file = path / _meta(path)["arrays"]["transitions/action"]["file"]
    data = np.fromfile(file, dtype=np.float32)
    data[5] += 1.0  # still finite
    data.tofile(file)
    with pytest.raises(DatabaseError, match="transitions/action") as err:
        load_database(path)
    assert err.value.check == "checksum" and err.value.key == "transitions/action"
    load_database(path, verify_checksums=False)  # the other checks pass


def test_nan_fails_finiteness(built):
    path, _ = built
    file = path / _meta(path)["arrays"]["samples/q"]["file"]
    data = np.fromfile(file, dtype=np.float32)
    data[0] = np.nan
    data.tofile(file)
    with pytest.raises(DatabaseError, match="non-finite") as err:
        load_database(path)
    assert err.value.check == "non_finite" and err.value.key == "samples/q"


def test_wrong_dtype_is_named(built):
    path, _ = built
    arrays = TensorDict.load_memmap(path / "arrays")
    arrays = arrays.clone()
    arrays["samples", "torque"] = arrays["samples", "torque"].to(torch.float64)
    arrays.memmap(path / "arrays", existsok=True)  # rewrites tensordict's files, not database.json
    with pytest.raises(DatabaseError, match="samples/torque") as err:
        load_database(path)
    assert err.value.check == "dtype" and err.value.key == "samples/torque"


def test_missing_metadata_and_files_are_named(built, tmp_path):
    path, _ = built
    meta = _meta(path)
    (path / meta["arrays"]["samples/qd"]["file"]).unlink()
    with pytest.raises(DatabaseError) as err:
        load_database(path)
    assert err.value.check == "missing_file" and err.value.key == "samples/qd"
    (path / "database.json").unlink()
    with pytest.raises(DatabaseError, match="database.json") as err:
        load_database(path)
    assert err.value.check == "missing_metadata"
    other = write(tmp_path / "db2")
    meta = _meta(other)
    del meta["n_dof"]
    (other / "database.json").write_text(json.dumps(meta))
    with pytest.raises(DatabaseError, match="n_dof") as err:
        load_database(other)
    assert err.value.check == "metadata"


def test_bad_samples_are_rejected_before_writing(tmp_path):
    s = synthetic_samples()
    s["x_meas"][1, 3, 0] = float("inf")
    with pytest.raises(ValueError, match=r"x_meas.*trajectories \[1\]"):
        write(tmp_path / "db", s)
    with pytest.raises(ValueError, match=r"samples_per_episode must be in \[1, 10\]"):
        write(tmp_path / "db", samples_per_episode=11)
    assert list(tmp_path.iterdir()) == []


def _ptr(x):
    return x.untyped_storage().data_ptr()


def test_replay_buffer_layout_values_and_no_copy(built):
    path, samples = built
    db = load_database(path)
    rb = make_replay_buffer(db, batch_size=8, seed=0)
    stored = rb.storage._storage
    for key in ("observation", "action", "desired", ("next", "observation"), ("next", "reward"), ("next", "done")):
        leaf = db.transitions.get(key)
        assert isinstance(leaf, MemoryMappedTensor) and Path(leaf.filename).is_relative_to(path)
        assert _ptr(stored.get(key)) == _ptr(leaf), key  # the storage IS the memmap
    batch = rb.sample()
    idx = batch["index"]
    traj, k = idx // (T - 1), idx % (T - 1)
    assert torch.equal(batch["observation"], samples["x_meas"][traj, k])
    assert torch.equal(batch["next", "observation"], samples["x_meas"][traj, k + 1])
    expected_reward = -(samples["x_set"][traj, k] - samples["x_des"][traj, k]).pow(2).sum(-1).sqrt()
    torch.testing.assert_close(batch["next", "reward"].squeeze(-1), expected_reward)
    torch.testing.assert_close(
        batch["next", "reward"], -(batch["action"] - batch["desired"]).norm(dim=-1, keepdim=True)
    )
    with pytest.raises(RuntimeError, match="doesn't allow writing"):
        rb.extend(batch)


def test_replay_buffer_epochs_ranges_and_reslicing(built):
    path, samples = built
    db = load_database(path)
    rb = make_replay_buffer(db, batch_size=6, sampler="without_replacement", drop_last=False, seed=1)
    seen = torch.cat([b["index"] for b in rb])
    assert sorted(seen.tolist()) == list(range(N_TRAJ * (T - 1)))
    # trajectories 1..2 only, as a view, with episodes of 2 transitions (the ablation's short episodes)
    rb = make_replay_buffer(
        db, batch_size=20, sampler="without_replacement", trajectories=(1, 3), samples_per_episode=2
    )
    assert _ptr(rb.storage._storage["observation"]) == _ptr(db.transitions["observation"])
    batch = next(iter(rb))
    assert set(batch["trajectory_id"].tolist()) <= {1, 2}
    k = batch["sample_index"]
    assert torch.equal(batch["next", "done"].squeeze(-1), (k % 2 == 1))
    assert torch.equal(batch["episode_id"], batch["trajectory_id"] * 5 + k // 2)
    assert not bool(db.transitions["next", "done"][1])  # the database itself is untouched
    rb = make_replay_buffer(db, batch_size=8, sampler="episodes", samples_per_episode=4, slice_len=4, seed=0)
    batch = rb.sample()
    for run in batch.reshape(2, 4).unbind(0):  # each run: 4 consecutive transitions of one episode
        assert run["episode_id"].unique().numel() == 1
        assert torch.equal(run["sample_index"], run["sample_index"][0] + torch.arange(4))
    rb = make_replay_buffer(db, batch_size=4, sampler="random", samples_per_episode=4, episode_end="terminated")
    batch = rb.sample()
    assert torch.equal(batch["next", "terminated"], batch["next", "done"])
    with pytest.raises(ValueError, match="samples_per_episode must be in"):
        make_replay_buffer(db, 4, samples_per_episode=0)
    with pytest.raises(ValueError, match="contiguous"):
        make_replay_buffer(db, 4, trajectories=range(0, 3, 2))


def test_d4rl_round_trip(built, tmp_path):
    path, samples = built
    db = load_database(path)
    for suffix in (".npz", ".hdf5"):
        if suffix == ".hdf5":
            pytest.importorskip("h5py")
        data = load_d4rl(export_d4rl(db, tmp_path / f"d4rl{suffix}"))
        n = N_TRAJ * (T - 1)
        assert data["observations"].shape == (n, 3) and data["rewards"].shape == (n,)
        x_meas = samples["x_meas"].numpy()
        np.testing.assert_array_equal(data["observations"], x_meas[:, :-1].reshape(n, 3))
        np.testing.assert_array_equal(data["next_observations"], x_meas[:, 1:].reshape(n, 3))
        np.testing.assert_array_equal(data["actions"], samples["x_set"].numpy()[:, :-1].reshape(n, 3))
        np.testing.assert_allclose(
            data["rewards"], -np.linalg.norm(data["actions"] - data["infos/desired"], axis=-1), rtol=1e-6
        )
        assert data["timeouts"].sum() == N_TRAJ * 3 and not data["terminals"].any()


def test_minari_export_is_loadable(built, tmp_path, monkeypatch):
    pytest.importorskip("h5py")
    minari = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    path, samples = built
    export_minari(
        load_database(path),
        "snake_rl/test-pid-v0",
        author_email="snake_rl@example.org",
        code_permalink="https://example.org/snake_rl",
    )
    ds = minari.load_dataset("snake_rl/test-pid-v0")
    assert ds.total_episodes == N_TRAJ * 3 and ds.total_steps == N_TRAJ * (T - 1)
    episodes = list(ds.iterate_episodes())
    bounds = [(0, 4), (4, 8), (8, 10)]
    for n, ep in enumerate(episodes):
        i, (a, b) = n // 3, bounds[n % 3]
        np.testing.assert_array_equal(ep.observations, samples["x_meas"][i, a : b + 1].numpy())
        np.testing.assert_array_equal(ep.actions, samples["x_set"][i, a:b].numpy())
        assert ep.truncations.tolist() == [False] * (b - a - 1) + [True]
        assert ep.observations.shape[0] == ep.actions.shape[0] + 1

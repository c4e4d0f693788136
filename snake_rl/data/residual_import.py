"""Import a robot's log of the residual MDP as a residual log: ``python -m snake_rl.data.import LOG ... --residual --out DIR``.

The log is a table (CSV, Parquet, HDF5) of samples recorded while something (an excitation, a
behaviour policy, a person) added set-point offsets to the desired tip on top of the robot's own
controller: the time, the desired tip, the measured tip and the offset applied (or the set-point,
the offset being ``x_set - x_des``), optionally the desired tip ahead, the behaviour policy's part of
the offset and the true tip error. The columns come from the mapping's ``columns`` and ``residual``
sections (:class:`~snake_rl.data.importing.Residual`; ``conf/import/default.yaml``); each run (a
file, or a value of ``columns.run``) is one stretch of consecutive samples.

It is validated as a trajectory log is (:func:`~snake_rl.data.importing.validate_run`: time, sample
time or ``--resample``, NaN, reach and units), plus: the offsets within ``residual.offset_bound``
(the env's action box), the path ahead within the reach, one row id per run, and enough samples per
run for one episode. Each refusal is a :class:`~snake_rl.data.importing.LogImportError` naming the
file, the row and the column (the command prints one line and exits 2).

Each run gives the transitions of :mod:`snake_rl.data.residual_log` (the online corrector's MDP):
at sample ``k`` the observation :func:`~snake_rl.envs.closed_loop_tracking.residual_observation`
of the desired tip, the path ahead (``residual.ahead`` columns, or the desired column ``h`` samples
later), the measured tip and the previous offset (zero before a run's first sample), the action
``offset_k / offset_bound``, the next sample's observation, its measured error
``|x_meas - x_des|`` (and true tip error, ``residual.tip_error``, else the measured one), and the
reward ``-error`` (``residual.reward: x_tip``: the true tip's). A run's transitions are cut into
episodes of ``residual.samples_per_episode`` (``done`` / ``truncated`` at each one's end; the
remainder is dropped and counted). Written by :func:`~snake_rl.data.storage.write_tree` (atomic,
sha256 of every array), with ``source: import``, the row names, the excitation's description and
amplitude and, from ``--database DB``, the configuration of the robot's database (so that
``+experiment=offline_residual env.database=DB env.log=DIR`` accepts it).

Torch is imported only to write: a refused log is reported before torch starts.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from snake_rl.data.importing import (
    POSITION_UNITS,
    SAMPLE_DT_DIGITS,
    SOURCE,
    ImportMapping,
    LogImportError,
    Run,
    _refuse,
    read_table,
    runs_of_table,
    validate_run,
)
from snake_rl.errors import ConfigError

AXES = "xyz"
#: Round-off allowed on the offset bound (a logged offset at the bound, printed with few digits).
BOUND_ROUNDOFF = 1e-6


def _add_residual_columns(table, runs: list[Run], mapping: ImportMapping) -> list[str]:
    """The residual columns of ``table`` into each run's arrays (SI units); returns the absent ones."""
    r = mapping.residual
    scale = POSITION_UNITS[mapping.units.position]
    have = set(table.numeric)
    wanted = {
        "offset": (r.offset, scale),
        "behaviour": (r.behaviour, scale),
        "tip_error": ([r.tip_error] if r.tip_error else None, 1.0),
        "ahead": ([r.ahead.format(h=h, axis=a) for h in r.lookahead for a in AXES] if r.ahead else None, scale),
    }
    absent = []
    for key, (names, factor) in wanted.items():
        if names is None or not any(n in have for n in names):
            absent.append(key)
            continue
        missing = [n for n in names if n not in have]
        if missing:
            raise LogImportError(
                f"{table.path}: column {missing[0]!r} (residual.{key}) not found, its other columns are; "
                f"the file has {sorted(have | set(table.text))}"
            )
        values = np.stack([table.numeric[n] for n in names], -1) * factor
        for run in runs:
            run.arrays[key] = (values[run.rows], names)
    if "offset" in absent and "x_set" not in runs[0].arrays:
        raise LogImportError(
            f"{table.path}: neither the offset columns {r.offset} (residual.offset) nor the set-point columns "
            f"{mapping.columns.x_set} (columns.x_set) found: a residual log needs the offset applied"
        )
    return absent


def _row_values(table, runs: list[Run], column: Optional[str]) -> Optional[list[str]]:
    """Each run's value of the row column (one per run, refused otherwise); None without the column."""
    if column is None or column not in table.text:
        return None
    cells = table.text[column]
    values = []
    for run in runs:
        v = cells[run.rows]
        other = np.flatnonzero(v != v[0])
        if other.size:
            _refuse(run, int(other[0]), column, f"row id {v[other[0]]!r} differs from the run's first, {v[0]!r}")
        values.append(str(v[0]).strip())
    return values


def _integral(s: str) -> Optional[int]:
    try:
        f = float(s)
    except ValueError:
        return None
    return int(f) if f.is_integer() and f >= 0 else None


def row_ids(values: list, runs: list[Run]) -> tuple[list[int], list[str]]:
    """``(row id per run, row names)``: integer values kept as ids (rows ``0 .. max``), names numbered
    in order of first appearance; a run without a value (``None``: no row column) is its own row."""
    if any(v is None for v in values):
        return list(range(len(runs))), [r.name for r in runs]
    ints = [_integral(v) for v in values]
    if all(i is not None for i in ints):
        return ints, [str(i) for i in range(max(ints) + 1)]
    order = list(dict.fromkeys(values))
    return [order.index(v) for v in values], order


def _check_residual(run: Run, mapping: ImportMapping) -> None:
    r = mapping.residual
    bound = r.offset_bound
    if "offset" in run.arrays:
        v, names = run.arrays["offset"]
        where = "offset"
    else:
        v = run.arrays["x_set"][0] - run.arrays["x_des"][0]
        names, where = run.arrays["x_set"][1], "x_set - x_des"
    bad = np.argwhere(np.abs(v[:-1]) > bound * (1 + BOUND_ROUNDOFF))  # a run's last offset is not used
    if bad.size:
        i, j = bad[0]
        _refuse(
            run,
            int(i),
            names[j],
            f"{where} = {v[i, j]:.4g} m is beyond residual.offset_bound ({bound:g} m, the corrector's action box)",
        )
    if "ahead" in run.arrays:
        a, names = run.arrays["ahead"]
        reach, margin = mapping.arm.reach, mapping.validation.reach_margin
        norm = np.linalg.norm(a.reshape(len(a), -1, 3), axis=-1)
        bad = np.argwhere(norm > reach + margin)
        if bad.size:
            i, h = bad[0]
            _refuse(run, int(i), names[3 * h], f"|ahead| = {norm[i, h]:.4g} m is beyond the arm's reach ({reach:g} m)")
    n_tr = len(run.t) - 1 - (0 if "ahead" in run.arrays else max(r.lookahead))
    if n_tr < r.samples_per_episode:
        raise LogImportError(
            f"{run.source}: {len(run.t)} samples give {max(n_tr, 0)} transitions, fewer than one episode of "
            f"residual.samples_per_episode = {r.samples_per_episode}"
            + (
                ""
                if "ahead" in run.arrays
                else f" (the path ahead shifted from x_des: the last {max(r.lookahead)} samples start no transition)"
            )
        )


def run_transitions(run: Run, mapping: ImportMapping) -> dict:
    """The transitions of one validated run as float64 / bool numpy arrays (the module docstring)."""
    r = mapping.residual
    L, H = list(r.lookahead), max(r.lookahead)
    scale, bound = r.feature_scale, r.offset_bound
    x_des, x_meas = run.arrays["x_des"][0], run.arrays["x_meas"][0]
    offset = run.arrays["offset"][0] if "offset" in run.arrays else run.arrays["x_set"][0] - x_des
    N = len(run.t)
    if "ahead" in run.arrays:
        ahead = run.arrays["ahead"][0].reshape(N, len(L), 3)
        n_obs = N
    else:
        n_obs = N - H
        ahead = np.stack([x_des[h : h + n_obs] for h in L], 1)
    prev = np.concatenate([np.zeros((1, 3)), offset[: n_obs - 1]], 0)
    obs = np.concatenate(
        [
            x_des[:n_obs],
            ((ahead[:n_obs] - x_des[:n_obs, None]) / scale).reshape(n_obs, -1),
            (x_meas[:n_obs] - x_des[:n_obs]) / scale,
            prev / bound,
        ],
        -1,
    )
    error = np.linalg.norm(x_meas[1:n_obs] - x_des[1:n_obs], axis=-1)
    tip = run.arrays["tip_error"][0][1:n_obs, 0] if "tip_error" in run.arrays else error
    behaviour = run.arrays["behaviour"][0] if "behaviour" in run.arrays else np.zeros_like(offset)
    n_tr = n_obs - 1
    n_ep = n_tr // r.samples_per_episode
    k = n_ep * r.samples_per_episode
    spe = r.samples_per_episode
    last = (np.arange(k) % spe) == spe - 1
    return {
        "observation": obs[:k],
        "next_observation": obs[1 : k + 1],
        "action": offset[:k] / bound,
        "behaviour_action": behaviour[:k] / bound,
        "error": error[:k],
        "tip_error": tip[:k],
        "reward": -(tip[:k] if r.reward == "x_tip" else error[:k]),
        "done": last,
        "t": run.t[:k],
        "sample_index": np.arange(k) % spe,
        "episodes": n_ep,
        "dropped": n_tr - k,
    }


def read_residual_runs(
    paths: Sequence[Path], mapping: ImportMapping, resample: Optional[float] = None
) -> tuple[list[Run], list[int], list[str], list[str], float]:
    """Every run of the files, validated: ``(runs, row id per run, row names, absent keys, sample_dt)``."""
    c, r = mapping.columns, mapping.residual
    text = {n for n in (c.run, c.name, r.trajectory) if n is not None}
    runs, values, absent_sets, dts = [], [], [], []
    for p in paths:
        table = read_table(Path(p), text)
        rs, absent = runs_of_table(table, mapping)
        absent = sorted(set(absent) | set(_add_residual_columns(table, rs, mapping)))
        values += _row_values(table, rs, r.trajectory) or [None] * len(rs)
        for run in rs:
            run, dt = validate_run(run, mapping, resample)
            _check_residual(run, mapping)
            runs.append(run)
            dts.append(dt)
        absent_sets.append((str(p), set(absent)))
    ids, names = row_ids(values, runs)
    first = absent_sets[0][1]
    for p, a in absent_sets[1:]:
        if a != first:
            raise LogImportError(
                f"{p}: holds columns for {sorted(first ^ a)} unlike {absent_sets[0][0]}; all logs need the same columns"
            )
    ref = dts[0]
    for run, dt in zip(runs[1:], dts[1:]):
        if abs(dt - ref) > mapping.validation.dt_tolerance * ref:
            raise LogImportError(
                f"{run.source}: sample time {dt:g} s, {runs[0].source} has {ref:g} s; one log has one sample time: "
                "resample with --resample DT"
            )
    dt = float(resample) if resample is not None else float(np.mean([np.diff(x.t).mean() for x in runs]))
    return runs, ids, names, sorted(first), float(f"{dt:.{SAMPLE_DT_DIGITS}g}")


def import_residual_logs(
    paths: Sequence[Path],
    out: Path,
    mapping: ImportMapping,
    *,
    database: Optional[Path] = None,
    resample: Optional[float] = None,
    samples_per_episode: Optional[int] = None,
    overwrite: bool = False,
) -> Path:
    """Read, validate and write a residual log (the module docstring); returns its directory."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise LogImportError(f"--out {out} exists; pass --overwrite to replace a log there")
    if resample is not None and not (isinstance(resample, (int, float)) and resample > 0):
        raise ConfigError(f"--resample must be a time step > 0 (s), got {resample!r}")
    if not paths:
        raise ConfigError("give one or more residual log files (CSV, Parquet, HDF5)")
    if samples_per_episode is not None:
        if samples_per_episode < 1:
            raise ConfigError(f"--samples-per-episode must be an integer >= 1, got {samples_per_episode}")
        mapping = dataclasses.replace(
            mapping, residual=dataclasses.replace(mapping.residual, samples_per_episode=int(samples_per_episode))
        )
    database_config = None
    if database is not None:
        from snake_rl.data.loading import read_metadata
        from snake_rl.data.storage import DatabaseError

        try:
            database_config = read_metadata(database)["config"]
        except DatabaseError as exc:  # not a trajectory database: one line
            raise LogImportError(f"--database {database}: {exc}") from None
    runs, ids, names, absent, dt = read_residual_runs(paths, mapping, resample)
    parts = [run_transitions(run, mapping) for run in runs]
    return write_residual_import(
        runs, ids, names, parts, absent, dt, out, mapping, database_config, paths, resample, overwrite
    )


def write_residual_import(
    runs, ids, names, parts, absent, dt, out, mapping, database_config, paths, resample, overwrite
) -> Path:
    """Write the transitions of every run (:func:`run_transitions`) as a residual log at ``out``."""
    import torch
    from tensordict import TensorDict

    from snake_rl.data import residual_config as rc
    from snake_rl.data.storage import write_tree
    from snake_rl.dtypes import float_dtype
    from snake_rl.envs.closed_loop_tracking import observation_dim

    r = mapping.residual
    spe = r.samples_per_episode
    dtype = float_dtype(mapping.dtype)
    n_ep_run = [p["episodes"] for p in parts]
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k not in ("episodes", "dropped")}
    n = len(cat["t"])
    episode = np.concatenate([e0 + np.arange(len(p["t"])) // spe for e0, p in zip(np.cumsum([0] + n_ep_run), parts)])
    traj = np.concatenate([np.full(len(p["t"]), i) for i, p in zip(ids, parts)])

    def f(key, shape=None):
        v = torch.from_numpy(np.ascontiguousarray(cat[key])).to(dtype)
        return v.reshape(shape) if shape else v

    done = torch.from_numpy(cat["done"]).reshape(n, 1)
    td = TensorDict(
        {
            "observation": f("observation"),
            "action": f("action"),
            "behaviour_action": f("behaviour_action"),
            "next": {
                "observation": f("next_observation"),
                "reward": f("reward", (n, 1)),
                "error": f("error", (n, 1)),
                "tip_error": f("tip_error", (n, 1)),
                "done": done,
                "truncated": done.clone(),
                "terminated": torch.zeros_like(done),
            },
            "t": f("t"),
            "trajectory_id": torch.from_numpy(traj.astype(np.int64)),
            "episode_id": torch.from_numpy(episode.astype(np.int64)),
            "sample_index": torch.from_numpy(cat["sample_index"].astype(np.int64)),
        },
        batch_size=[n],
    )
    off = cat["action"] * r.offset_bound
    exc = off - cat["behaviour_action"] * r.offset_bound
    n_ep = int(sum(n_ep_run))
    if database_config is None:
        database_config = {
            "source": SOURCE,
            "controller": mapping.controller,
            "arm": dataclasses.asdict(mapping.arm),
            "sample_dt": dt,
        }
    stats = {
        "applied_offset": {
            "rms_m": float(np.sqrt(np.mean(off**2))),
            "max_abs_m": float(np.abs(off).max()),
            "at_bound_share": float(np.mean(np.abs(off) >= r.offset_bound * (1 - 1e-9))),
        },
        "excitation_part": {"rms_m": float(np.sqrt(np.mean(exc**2))), "max_abs_m": float(np.abs(exc).max())},
    }
    meta = {
        "format": rc.FORMAT,
        "format_version": rc.FORMAT_VERSION,
        "source": SOURCE,
        "n_transitions": n,
        "n_episodes": n_ep,
        "observation_dim": observation_dim(len(r.lookahead)),
        "dtype": mapping.dtype,
        "sample_dt": dt,
        "samples_per_episode": spe,
        "robot_time_s": n_ep * spe * dt,
        "budget_minutes": n_ep * spe * dt / 60.0,
        "row_names": names,
        "excitation": {
            "kind": "logged",
            "description": r.excitation,
            "amplitude_m": r.excitation_amplitude,
            "offset_bound_m": r.offset_bound,
            "measured": stats,
        },
        "database_config": database_config,
        "config": {
            "samples_per_episode": spe,
            "sample_dt": dt,
            "lookahead": list(r.lookahead),
            "feature_scale": r.feature_scale,
            "offset_bound": r.offset_bound,
            "reward": r.reward,
            "dtype": mapping.dtype,
        },
        "extra": {
            "import": {
                "sources": [str(Path(p).resolve()) for p in paths],
                "runs": [
                    {
                        "source": run.source,
                        "name": run.name,
                        "row": int(i),
                        "episodes": p["episodes"],
                        "dropped_transitions": p["dropped"],
                    }
                    for run, i, p in zip(runs, ids, parts)
                ],
                "absent": absent,
                "ahead": "logged" if "ahead" not in absent else "x_des shifted by the look-ahead",
                "resample": resample,
                "units": dataclasses.asdict(mapping.units),
                "mapping": mapping.to_dict(),
            },
            "build": {
                "mean_measured_error_m": float(cat["error"].mean()),
                "mean_tip_error_m": float(cat["tip_error"].mean()),
            },
        },
    }
    try:
        return write_tree(TensorDict({"transitions": td}, batch_size=[]), out, meta, overwrite)
    except FileExistsError as exc:
        raise LogImportError(str(exc)) from exc


__all__ = ["import_residual_logs", "read_residual_runs", "run_transitions", "write_residual_import"]

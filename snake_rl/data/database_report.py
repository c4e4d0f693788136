"""Report on the data-generating controller, in the paper's form (Table 2, Figures 9 and 10).

``python -m snake_rl.data.report DIR [--out OUT] [--trajectory I]`` loads the database ``DIR``
and writes to ``OUT`` (default ``DIR/report``):

* ``report.json`` / ``report.md``: on the report trajectory (default: the first one named
  ``paper_circle``) and pooled over all trajectories, the statistics of the tip
  error ``|x_meas - x_des|`` (measured tip, with sensor noise) and ``|x_tip - x_des|`` (true tip):
  the paper's "Average" (mean error), the paper's "MSE" (which is the error's variance: its
  figures are below the squared averages) and the true mean squared error, beside the paper's
  Table 2 FWA-BPNN-PID column (average 0.0119 m, "MSE" 2.543e-5);
* ``fig9_circle_3d.png`` (desired and measured tip path in 3-D and in the x-z plane, the paper's
  Figure 9) and ``fig10_circle_xyz.png`` (x, y, z against time, the paper's Figure 10);
* ``errors_by_trajectory.png``: the mean tip error of every trajectory, by kind.

Statistics use :func:`snake_rl.trajectories.tracking_errors.error_stats` over the samples of the chosen
trajectories (every sample, t = 0 included).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch
from matplotlib.figure import Figure

from snake_rl import atomic
from snake_rl.data.loading import load_database
from snake_rl.data.storage import TrajectoryDatabase
from snake_rl.errors import cli
from snake_rl.trajectories.tracking_errors import error_stats, tip_errors

#: The paper's Table 2, FWA-BPNN-PID column: average tip error (m) and its "MSE" (the variance, m^2).
PAPER_TABLE2 = {"mean_error": 0.0119, "error_var": 2.543e-5}
#: Smallest half-width (m) of the 3-D plot's cube, so that micrometre wiggles are not blown up.
MIN_HALF_RANGE = 0.01


def report_trajectory(db: TrajectoryDatabase, trajectory: Optional[int] = None) -> int:
    """The row to report on: ``trajectory`` if given, else the ``paper_circle``, else 0."""
    if trajectory is not None:
        if not -db.n_trajectories <= trajectory < db.n_trajectories:
            raise ValueError(f"trajectory must be in [-{db.n_trajectories}, {db.n_trajectories - 1}], got {trajectory}")
        return trajectory % db.n_trajectories
    names = db.trajectory_names
    return names.index("paper_circle") if "paper_circle" in names else 0


def controller_stats(db: TrajectoryDatabase, trajectory: Optional[int] = None) -> dict:
    """Error statistics of the report trajectory, of all trajectories and of each kind (JSON-ready)."""
    row = report_trajectory(db, trajectory)
    x_des, x_meas, x_tip = (db.samples.get(k).to(torch.float64) for k in ("x_des", "x_meas", "x_tip"))
    e_meas, e_tip = tip_errors(x_meas, x_des), tip_errors(x_tip, x_des)
    by_kind = {}
    for kind in sorted(set(db.trajectory_names)):
        rows = [i for i, n in enumerate(db.trajectory_names) if n == kind]
        by_kind[kind] = {
            "n_trajectories": len(rows),
            "measured": error_stats(e_meas[rows]),
            "true": error_stats(e_tip[rows]),
        }
    return {
        "database": str(db.path),
        "controller": db.meta.get("config", {}).get("controller"),
        "report_trajectory": {
            "index": row,
            "name": db.trajectory_names[row],
            "measured": error_stats(e_meas[row]),
            "true": error_stats(e_tip[row]),
        },
        "all_trajectories": {
            "n_trajectories": db.n_trajectories,
            "measured": error_stats(e_meas),
            "true": error_stats(e_tip),
        },
        "by_kind": by_kind,
        "per_trajectory_mean_error": e_meas.mean(-1).tolist(),
        "paper_table2_fwa_bpnn_pid": PAPER_TABLE2,
        "sample_dt": db.sample_dt,
        "n_samples": db.n_samples,
        "failed": [
            {k: f.get(k) for k in ("drawn_index", "name", "reason")}
            for f in db.meta.get("extra", {}).get("build", {}).get("failed", [])
        ],
    }


def _fmt_row(name: str, s: dict) -> str:
    return (
        f"| {name} | {s['mean_error']:.4g} | {s['error_var']:.4g} | {s['mse']:.4g} | {s['rmse']:.4g} | "
        f"{s['max_error']:.4g} | {s['n_samples']} |"
    )


def markdown(stats: dict) -> str:
    """``report.md`` text of :func:`controller_stats`' result."""
    rt = stats["report_trajectory"]
    head = (
        '| tip error (m) | Average | "MSE" = variance (m^2) | true MSE (m^2) | RMSE | max | samples |\n'
        "| --- | --- | --- | --- | --- | --- | --- |"
    )
    lines = [
        f"# Data-generating controller: {stats['controller']}",
        "",
        f"Database `{stats['database']}`: {stats['all_trajectories']['n_trajectories']} trajectories x "
        f"{stats['n_samples']} samples every {stats['sample_dt']} s. Errors are |tip - desired| (Euclidean).",
        "",
        head,
        f"| paper Table 2, FWA-BPNN-PID | {PAPER_TABLE2['mean_error']} | {PAPER_TABLE2['error_var']} | - | - | - | - |",
        _fmt_row(f"trajectory {rt['index']} ({rt['name']}), measured", rt["measured"]),
        _fmt_row(f"trajectory {rt['index']} ({rt['name']}), true tip", rt["true"]),
        _fmt_row("all trajectories, measured", stats["all_trajectories"]["measured"]),
        _fmt_row("all trajectories, true tip", stats["all_trajectories"]["true"]),
    ]
    for kind, s in stats["by_kind"].items():
        lines.append(_fmt_row(f"{kind} ({s['n_trajectories']}), measured", s["measured"]))
    if stats["failed"]:
        lines += ["", f"{len(stats['failed'])} drawn trajectories were left out because their closed loop failed:", ""]
        lines += [f"- drawn trajectory {f['drawn_index']} ({f['name']}): {f['reason']}" for f in stats["failed"]]
    lines += [
        "",
        'The paper\'s "MSE" is the variance of the error (its figures are below the squared averages);',
        "the true mean squared error is mean^2 + variance.",
        "",
    ]
    return "\n".join(lines)


def plot_report(db: TrajectoryDatabase, out: Path, trajectory: Optional[int] = None) -> list[Path]:
    """Write the three PNG figures (module docstring) to ``out``; returns their paths."""
    row = report_trajectory(db, trajectory)
    name = db.trajectory_names[row]
    t = db.samples.get("t")[row].numpy()
    des, meas = db.samples.get("x_des")[row].numpy(), db.samples.get("x_meas")[row].numpy()
    paths = []

    fig = Figure(figsize=(11, 4.8))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(des[:, 0], des[:, 2], des[:, 1], "b-", label="desired")
    ax.plot(meas[:, 0], meas[:, 2], meas[:, 1], "r--", label="measured")
    pts = np.concatenate([des, meas], 0)[:, [0, 2, 1]]
    mid, half = (pts.max(0) + pts.min(0)) / 2, max(float((pts.max(0) - pts.min(0)).max()) / 2, MIN_HALF_RANGE)
    ax.set_xlim(mid[0] - half, mid[0] + half), ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x (m)"), ax.set_ylabel("z (m)"), ax.set_zlabel("y (m, up)")
    ax.set_title(f"trajectory {row} ({name}): tip path")
    ax.legend()
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(des[:, 0], des[:, 2], "b-", label="desired")
    ax2.plot(meas[:, 0], meas[:, 2], "r--", label="measured")
    ax2.set_xlabel("x (m)"), ax2.set_ylabel("z (m)"), ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_title("x-z view (from above)")
    ax2.legend()
    fig.tight_layout()
    paths.append(out / "fig9_circle_3d.png")
    atomic.save_figure(fig, paths[-1], dpi=110)

    fig = Figure(figsize=(8, 7))
    axes = fig.subplots(3, 1, sharex=True)
    for i, (ax, lab) in enumerate(zip(axes, "xyz")):
        ax.plot(t, des[:, i], "b-", label="desired (output data set)")
        ax.plot(t, meas[:, i], "r--", label="measured (input data set)")
        ax.set_ylabel(f"{lab} (m)")
        ax.ticklabel_format(axis="y", useOffset=False)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(f"trajectory {row} ({name}): tip coordinates, one sample every {db.sample_dt} s")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    paths.append(out / "fig10_circle_xyz.png")
    atomic.save_figure(fig, paths[-1], dpi=110)

    err = tip_errors(db.samples.get("x_meas").to(torch.float64), db.samples.get("x_des").to(torch.float64)).mean(-1)
    kinds = sorted(set(db.trajectory_names))
    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    for j, kind in enumerate(kinds):
        rows = [i for i, n in enumerate(db.trajectory_names) if n == kind]
        ax.scatter(rows, err[rows].numpy(), label=kind, s=14, color=f"C{j}")
    ax.set_xlabel("trajectory")
    ax.set_ylabel("mean tip error (m)")
    ax.set_title(f"{db.meta.get('config', {}).get('controller')}: mean |x_meas - x_des| per trajectory")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "errors_by_trajectory.png")
    atomic.save_figure(fig, paths[-1], dpi=110)
    return paths


def write_report(path, out=None, trajectory: Optional[int] = None, plots: bool = True) -> dict:
    """Load the database ``path``, write ``report.json``, ``report.md`` and (if ``plots``) the figures to ``out``."""
    db = load_database(path)
    out = Path(out) if out is not None else db.path / "report"
    out.mkdir(parents=True, exist_ok=True)
    stats = controller_stats(db, trajectory)
    atomic.write_text(out / "report.json", json.dumps(stats, indent=2))
    atomic.write_text(out / "report.md", markdown(stats))
    stats["figures"] = [str(p) for p in plot_report(db, out, trajectory)] if plots else []
    return stats


@cli("snake_rl.data.report")
def main(argv: Optional[Sequence[str]] = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m snake_rl.data.report", description=__doc__.split("\n")[0])
    ap.add_argument("database", help="database directory")
    ap.add_argument("--out", default=None, help="output directory (default DATABASE/report)")
    ap.add_argument("--trajectory", type=int, default=None, help="trajectory row (default: the paper circle)")
    ap.add_argument("--no-plots", action="store_true", help="statistics only")
    ap.add_argument("--debug", action="store_true", help="show the traceback of an expected error")
    args = ap.parse_args(argv)
    stats = write_report(args.database, args.out, args.trajectory, plots=not args.no_plots)
    print(markdown(stats))
    for p in stats["figures"]:
        print("wrote", p)


if __name__ == "__main__":
    main()

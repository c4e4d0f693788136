"""Training figures (matplotlib's object API, PNG) from ``metrics.csv`` / ``eval.csv``.

``training_curves.png`` is drawn like the paper's Figures 7, 8 and 11: episode reward (blue),
average reward (red) and the episode Q0 (cyan) against the episode number. ``losses.png`` shows
the critic and actor losses, ``eval.png`` the evaluation metrics against the episode count.

The figures are ``matplotlib.figure.Figure`` objects saved directly (no ``pyplot``, no global
backend switch: a process that also opens an interactive window keeps its backend), and
matplotlib is imported at the first figure, so a run that draws none does not import it.
"""

from __future__ import annotations

import os

from snake_rl.training.logging import read_csv

SYMLOG_ABOVE = 1e5  # switch the reward axis to symlog when |reward| or |Q0| exceeds this
SYMLOG_LINTHRESH = 100.0


def plot_training(run_dir: str, title: str = "") -> list[str]:
    """Write the figures of ``run_dir``; returns the paths written."""
    from matplotlib.figure import Figure

    written = []
    rows = read_csv(os.path.join(run_dir, "metrics.csv"))
    if rows:
        ep = [r["episode"] for r in rows]
        fig = Figure(figsize=(8, 4.5))
        ax = fig.subplots()
        ax.plot(ep, [r["episode_reward"] for r in rows], color="tab:blue", lw=0.8, label="episode reward")
        ax.plot(ep, [r["average_reward"] for r in rows], color="tab:red", lw=1.2, label="average reward")
        ax.plot(ep, [r["episode_q0"] for r in rows], color="c", lw=0.8, label="episode Q0")
        ax.set_xlabel("episode")
        ax.set_ylabel("reward")
        values = [abs(r[k]) for r in rows for k in ("episode_reward", "episode_q0") if r[k] == r[k]]
        if values and max(values) > SYMLOG_ABOVE:
            ax.set_yscale("symlog", linthresh=SYMLOG_LINTHRESH)  # diverging episodes span decades
        ax.set_title(title or "training progress")
        ax.grid(alpha=0.3)
        ax.legend()
        written.append(_save(fig, run_dir, "training_curves.png"))

        fig = Figure(figsize=(8, 4.5))
        ax = fig.subplots()
        for key, color in (("loss_critic", "tab:purple"), ("loss_actor", "tab:green")):
            ax.plot(ep, [r[key] for r in rows], color=color, lw=0.8, label=key)
        ax.set_xlabel("episode")
        ax.set_yscale("symlog")
        ax.grid(alpha=0.3)
        ax.legend()
        written.append(_save(fig, run_dir, "losses.png"))

    eval_path = os.path.join(run_dir, "eval.csv")
    if os.path.exists(eval_path):
        erows = read_csv(eval_path)
        keys = [k for k in (erows[0] if erows else {}) if k not in ("episode", "requested")]
        if erows and keys:
            fig = Figure(figsize=(7, 1.8 * len(keys)))
            axes = fig.subplots(len(keys), 1, sharex=True, squeeze=False)
            ep = [r["episode"] for r in erows]
            for ax, k in zip(axes[:, 0], keys):
                ax.plot(ep, [r[k] for r in erows], "o-")
                ax.set_ylabel(k, fontsize=8)
                ax.grid(alpha=0.3)
            axes[-1, 0].set_xlabel("episode")
            written.append(_save(fig, run_dir, "eval.png"))
    return written


def _save(fig, run_dir: str, name: str) -> str:
    path = os.path.join(run_dir, name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path

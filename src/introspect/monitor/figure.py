"""The monitor's figure: one succeeding and one failing episode's internal state, step by step, with the
time axis stretched per phase so that both episodes' decision points line up."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from introspect.env import BEHAVIOURS
from introspect.fileio import atomic_write_bytes
from introspect.monitor.records import DECISIONS, MonitorRecord
from introspect.records import JSONRecord

LATENT_LINES = 3  # the latent dimensions drawn: those that vary most over the record
COLOURS = {True: "#1f77b4", False: "#d62728"}  # succeeded, failed


@dataclass(frozen=True)
class FigureEpisodes(JSONRecord):
    """Which episodes the figure shows (None: the record holds no episode of that outcome)."""

    succeeded: int | None
    failed: int | None
    latent_dims: list[int]


def pick_episodes(record: MonitorRecord) -> tuple[int | None, int | None]:
    """The first succeeding episode, and the first failing one that reached the last decision point (a
    failure the phases' tests did not show), else the first failing one."""
    ok = np.flatnonzero(record.success)
    bad = np.flatnonzero(~record.success)
    late = [e for e in bad if record.decision_steps[e, DECISIONS - 1] >= 0]
    failed = late[0] if late else (bad[0] if len(bad) else None)
    return (int(ok[0]) if len(ok) else None), (None if failed is None else int(failed))


def phase_time(record: MonitorRecord, episode: int) -> tuple[np.ndarray, np.ndarray]:
    """The episode's rows and their time on the stretched axis: phase k's steps spread over [k, k + 1)."""
    rows = np.flatnonzero(record.episode == episode)
    phase = record.phase[rows]
    t = np.zeros(len(rows))
    for k in range(DECISIONS):
        mine = phase == k
        n = int(mine.sum())
        t[mine] = k + np.arange(n) / max(n, 1)
    return rows, t


def plot_traces(record: MonitorRecord, path: str | Path, title: str) -> FigureEpisodes:
    """Reconstruction error, KL and the most varying latent means of the episodes :func:`pick_episodes`
    picks, written atomically as a PNG to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    succeeded, failed = pick_episodes(record)
    dims = [int(d) for d in np.argsort(-record.state.latent_mean.var(axis=0))[:LATENT_LINES]] \
        if len(record.phase) else []
    fig = Figure(figsize=(9.0, 7.5), dpi=110, layout="constrained")  # room for a title of several lines
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    panels = [("reconstruction error", lambda rows: record.state.recon_error[rows]),
              ("KL to the prior", lambda rows: record.state.kl[rows])]
    for episode in (succeeded, failed):
        if episode is None:
            continue
        ok = bool(record.success[episode])
        rows, t = phase_time(record, episode)
        heads = "-".join(str(record.behaviour[rows][record.phase[rows] == k][0])
                         for k in range(DECISIONS) if (record.phase[rows] == k).any())
        label = f"episode {episode}: {'succeeded' if ok else 'failed'} (heads {heads})"
        for ax, (_, values) in zip(axes, panels):
            ax.plot(t, values(rows), color=COLOURS[ok], label=label, lw=1.4)
        for j, d in enumerate(dims):
            axes[2].plot(t, record.state.latent_mean[rows, d], color=COLOURS[ok], lw=1.2,
                         ls=("-", "--", ":")[j % 3], label=f"{label}, z{d}")
    for ax, (name, _) in zip(axes, panels):
        ax.set_ylabel(name)
    axes[2].set_ylabel("latent means")
    for ax in axes:
        for k in range(1, DECISIONS):
            ax.axvline(k, color="0.5", lw=0.8, ls="--")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[2].legend(fontsize=7, loc="upper right", ncol=2)
    axes[2].set_xticks([k + 0.5 for k in range(DECISIONS)], [f"{b} (steps stretched)" for b in BEHAVIOURS])
    axes[2].set_xlim(0, DECISIONS)
    missing = [what for what, e in (("succeeding", succeeded), ("failing", failed)) if e is None]
    fig.suptitle(title + "".join(f"\n(no {what} episode in this record)" for what in missing), fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return FigureEpisodes(succeeded, failed, dims)

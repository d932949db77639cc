"""Where everything lives in a sweep folder (what :mod:`introspect.rundir` is for one run).

Paths are relative to the sweep folder: jobs carry them, so a job's files can travel to a
remote worker and back. :class:`SweepLayout` turns them into paths under one folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from introspect.behaviours.io import BEHAVIOURS_FILE
from introspect.experiments.presets import PRESET_FILE

COSTS_DIR = "costs"  # costs/<job key>.json per job; costs/sweep.json: the sessions (workers, wall) of the sweep
SWEEP_LOG = f"{COSTS_DIR}/sweep.json"
FIGURES_DIR = "figures"
TSNE_PNG, TSNE_JSON = f"{FIGURES_DIR}/fig4_tsne.png", f"{FIGURES_DIR}/fig4_tsne.json"
VIDEO_GIF = f"{FIGURES_DIR}/video.gif"
META_FILE = "meta.json"  # the report's header: wall time, command, machine, date


def noise_folder(noise: float) -> str:
    """A noise level in folder names and job keys: ``0.05 -> "noise_0.05"``."""
    return f"noise_{noise:.2f}"


class GroupKey(NamedTuple):
    """One group of the statistics: the seeds of one (experiment, noise level, variant)."""

    exp: int
    noise: float
    variant: str


def draw_prefix(draw: int) -> str:
    """Where a feature-network draw's files sit: draw 0 (the only one of most sweeps) at the top of the sweep
    folder, draw d under ``fe_<d>/``."""
    return f"fe_{draw}/" if draw else ""


@dataclass(frozen=True, order=True)
class RunKey:
    """Which choreographer run: experiment, noise level, variant, seed, and the feature-network draw it reads."""

    exp: int
    noise: float
    variant: str
    seed: int
    draw: int = 0

    @property
    def folder(self) -> str:
        seed = f"seed_{self.seed}" if self.draw == 0 else f"fe_{self.draw}-seed_{self.seed}"  # the same depth
        return f"runs/exp{self.exp}/{noise_folder(self.noise)}/{self.variant}/{seed}"

    @property
    def group(self) -> GroupKey:
        """The seeds of one (experiment, noise, variant) are one group of the statistics."""
        return GroupKey(self.exp, self.noise, self.variant)


RUNS_GLOB = "runs/*/*/*/*"  # every run folder (RunKey.folder's depth)


def behaviours_dir(draw: int = 0) -> str:
    """The behaviours the sweep clones (once per draw, noise-free)."""
    return f"{draw_prefix(draw)}behaviours/{noise_folder(0.0)}"


def behaviours_file(draw: int = 0) -> str:
    return f"{behaviours_dir(draw)}/{BEHAVIOURS_FILE}"


def introspection_dir(noise: float, draw: int = 0) -> str:
    return f"{draw_prefix(draw)}introspection/{noise_folder(noise)}"


def activations_file(noise: float, draw: int = 0) -> str:
    """The activation dataset of a noise level (of a draw's FE)."""
    return f"{introspection_dir(noise, draw)}/activations.npz"


def vae_file(noise: float, draw: int = 0) -> str:
    """The VAE of a noise level (of a draw's FE)."""
    return f"{introspection_dir(noise, draw)}/vae.pt"


# The job keys that are no output folder (a behaviours job, a run or a monitored record is keyed by its folder).
# Keys name the jobs' cost records (costs/<key>.json): a sweep resumed by newer code must find the same ones.
def activations_key(noise: float, draw: int = 0) -> str:
    """The job key of a noise level's activation recording (of a draw's FE): ``[fe_<d>/]activations/noise_0.05``."""
    return f"{draw_prefix(draw)}activations/{noise_folder(noise)}"


def vae_key(noise: float, draw: int = 0) -> str:
    """The job key of a noise level's VAE (of a draw's FE): ``[fe_<d>/]vae/noise_0.05``."""
    return f"{draw_prefix(draw)}vae/{noise_folder(noise)}"


# Experiment 4 (ours): the monitored controllers' records, the briefly trained choreographer, the tables.
MONITOR_DIR = "monitor"
BRIEF_RUN = f"{MONITOR_DIR}/brief-choreographer"
# the tables of each task: failure and phase read each record with its own noise level's VAE; the noise task
# reads every record with the noise-0 VAE
MONITOR_FAILURE_TABLES = f"{MONITOR_DIR}/tables-failure"
MONITOR_PHASE_TABLES = f"{MONITOR_DIR}/tables-phase"
MONITOR_NOISE_TABLES = f"{MONITOR_DIR}/tables-noise"


def monitor_dir(controller: str, noise: float) -> str:
    """One monitored record: a controller (a :class:`~.sweep.plan.Monitored` value) at one noise level."""
    return f"{MONITOR_DIR}/{controller}/{noise_folder(noise)}"


def cost_file(job_key: str) -> str:
    return f"{COSTS_DIR}/{job_key}.json"


@dataclass(frozen=True)
class SweepLayout:
    """The paths of one sweep folder."""

    root: Path

    def __truediv__(self, rel: str) -> Path:
        return Path(self.root) / rel

    @property
    def preset(self) -> Path:
        return self / PRESET_FILE

    @property
    def sweep_log(self) -> Path:
        return self / SWEEP_LOG

    @property
    def meta(self) -> Path:
        return self / META_FILE

    def cost(self, job_key: str) -> Path:
        return self / cost_file(job_key)

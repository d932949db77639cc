"""The monitor stage's configs: the monitored episodes and the prediction tables. Torch-free, so that
``--help`` reads them at once."""

from __future__ import annotations

from dataclasses import dataclass

from introspect.options import Config, episodes_option, noise_option, option, seed_option

FAILURE, NOISE, PHASE = "failure", "noise", "phase"  # the three prediction tasks (monitor.tasks)
TASKS = (FAILURE, NOISE, PHASE)
MAX_MONITOR_EPISODES = 100_000  # the record is kept in memory: ~50 kB an episode


@dataclass
class MonitorConfig(Config):
    """The monitored episodes: the options of ``introspect monitor``, one field each."""

    episodes: int = episodes_option(200, "monitored episodes", high=MAX_MONITOR_EPISODES,
                                    why="the record is kept in memory, ~50 kB an episode")
    noise: float = noise_option("observation noise level on the network input, in [0, 1]")
    seed: int = seed_option(0, "seed of the episodes (their positions, noise and sampling)")


@dataclass
class PredictConfig(Config):
    """The prediction tables: the options of ``introspect predict-state``, one field each."""

    folds: int = option(5, "cross-validation folds, grouped by episode", low=2, high=50,
                        why="each fold's test set would hold a few episodes")
    seed: int = seed_option(0, "seed of the folds and of the classifier (random_state)")
    permuted: bool = option(True, "skip the control on labels permuted across episodes (halves the time)",
                            flag="--no-permuted")
    task: str = option("all", "which tables", choices=("all", *TASKS))

"""The environment stage's configs: torch- and MuJoCo-free, so that ``--help`` reads them at once."""

from __future__ import annotations

from dataclasses import dataclass

from introspect.env.options import block_yaw_option, goal_option
from introspect.options import Config, episodes_option, noise_option, seed_option

# Lanes of a lockstep evaluation (run_lockstep): the episodes batched in one forward. Part of what a run
# computes (the batch size can move a matmul's last bits); beyond ~25 the batch saves no more overhead.
LOCKSTEP_LANES = 25


@dataclass
class EvaluationConfig(Config):
    """Episodes run to measure a fixed policy (the expert; the learned behaviours)."""

    episodes: int = episodes_option(100, "episodes to run")
    seed: int = seed_option(0, "run seed")
    noise: float = noise_option("observation noise level in [0, 1]")
    goal: str = goal_option()
    block_yaw: str = block_yaw_option()

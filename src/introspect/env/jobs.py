"""The environment stage's entry point (the CLI's ``expert``): run the hand-coded expert."""

from __future__ import annotations

from dataclasses import dataclass

from introspect.env.expert import ExpertDriver
from introspect.env.options import EnvOptions, block_yaw_option, goal_option
from introspect.env.runner import EpisodeRunner, make_env, run_episodes, summarize
from introspect.env.seeds import EXPERT_STREAM
from introspect.options import Config, episodes_option, noise_option, seed_option


@dataclass
class EvaluationConfig(Config):
    """Episodes run to measure a fixed policy (the expert; the learned behaviours)."""

    episodes: int = episodes_option(100, "episodes to run")
    seed: int = seed_option(0, "run seed")
    noise: float = noise_option("observation noise level in [0, 1]")
    goal: str = goal_option()
    block_yaw: str = block_yaw_option()


def evaluate_expert(config: EvaluationConfig, progress: bool = False) -> dict[str, float | int | str]:
    """Run the expert for ``config.episodes`` episodes: success and where episodes timed out."""
    config.validate()
    runner = EpisodeRunner(make_env(EnvOptions.of(config)), config.noise)
    results = run_episodes(runner, ExpertDriver(), config.episodes, config.seed, EXPERT_STREAM, progress=progress,
                           desc="expert")
    return {**summarize(results), "seed": config.seed, "noise": config.noise, "goal": config.goal,
            "block_yaw": config.block_yaw}

"""The environment stage's entry point (the CLI's ``expert``): run the hand-coded expert."""

from __future__ import annotations

from dataclasses import dataclass

from introspect.env.expert import ExpertDriver
from introspect.env.runner import EXPERT_STREAM, EpisodeRunner, make_env, run_episodes, summarize
from introspect.options import check_fields, episodes_option, noise_option, seed_option


@dataclass
class ExpertConfig:
    episodes: int = episodes_option(100, "episodes to run")
    seed: int = seed_option(0, "run seed")
    noise: float = noise_option("observation noise level in [0, 1] (applied, but never reaches the expert)")

    def validate(self) -> None:
        check_fields(self)


def evaluate_expert(config: ExpertConfig, progress: bool = False) -> dict:
    """Run the expert for ``config.episodes`` episodes: success and where episodes timed out."""
    config.validate()
    runner = EpisodeRunner(make_env(), config.noise)
    results = run_episodes(runner, ExpertDriver(), config.episodes, config.seed, EXPERT_STREAM, progress=progress,
                           desc="expert")
    return {**summarize(results), "seed": config.seed, "noise": config.noise}

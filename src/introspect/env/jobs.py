"""The environment stage's entry point (the CLI's ``expert``): run the hand-coded expert."""

from __future__ import annotations

from introspect.env.config import EvaluationConfig
from introspect.env.expert import ExpertDriver
from introspect.env.options import EnvOptions
from introspect.env.runner import EpisodeRunner, make_env, run_episodes, summarize
from introspect.env.seeds import EXPERT_STREAM


def evaluate_expert(config: EvaluationConfig, progress: bool = False) -> dict[str, float | int | str]:
    """Run the expert for ``config.episodes`` episodes: success and where episodes timed out."""
    config.validate()
    runner = EpisodeRunner(make_env(EnvOptions.of(config)), config.noise)
    results = run_episodes(runner, ExpertDriver(), config.episodes, config.seed, EXPERT_STREAM, progress=progress,
                           desc="expert")
    return {**summarize(results), "seed": config.seed, "noise": config.noise, "goal": config.goal,
            "block_yaw": config.block_yaw}

"""The environment stage's entry point (the CLI's ``expert``): run the hand-coded expert."""

from __future__ import annotations

from introspect.env.expert import ExpertDriver
from introspect.env.runner import EXPERT_STREAM, EpisodeRunner, make_env, run_episodes, summarize


def evaluate_expert(episodes: int, seed: int = 0, noise: float = 0.0, progress: bool = False) -> dict:
    """Run the expert for ``episodes`` episodes; noise is applied but never reaches the expert."""
    runner = EpisodeRunner(make_env(), noise)
    results = run_episodes(runner, ExpertDriver(), episodes, seed, EXPERT_STREAM, progress=progress, desc="expert")
    return {**summarize(results), "seed": seed, "noise": noise}

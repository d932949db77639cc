"""The behaviours stage's entry points, called by the CLI and by the sweep alike.

``train_behaviours`` (staged cloning into a run folder; the algorithm is ``cloning.py``) and
``evaluate_behaviours`` (the learned heads drive every phase in the fixed order).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from introspect.behaviours.cloning import CloningConfig, train_behaviours
from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.env.runner import BEHAVIOUR_EVAL_STREAM, EpisodeRunner, make_env, run_episodes, summarize
from introspect.env.jobs import EvaluationConfig
from introspect.options import seed_option

__all__ = ["BehaviourEvaluationConfig", "CloningConfig", "evaluate_behaviours", "train_behaviours"]


@dataclass
class BehaviourEvaluationConfig(EvaluationConfig):
    seed: int = seed_option(123, "evaluation seed")


def evaluate_behaviours(behaviours: ReactiveNet | str | Path | None, config: BehaviourEvaluationConfig,
                        progress: bool = False) -> dict:
    """The learned heads drive all phases in the fixed order; success and time-outs.

    ``behaviours``: the network, or where to load it from (None: the shipped behaviours)."""
    config.validate()
    net = behaviours if isinstance(behaviours, ReactiveNet) else load_behaviours(behaviours)
    torch.set_num_threads(1)
    policy = FrozenPolicy(net)
    runner = EpisodeRunner(make_env(), config.noise, policy.approach_input_offset)
    results = run_episodes(runner, HeadsDriver(policy), config.episodes, config.seed,
                           BEHAVIOUR_EVAL_STREAM, progress=progress, desc="behaviours")
    return {**summarize(results), "seed": config.seed, "noise": config.noise}

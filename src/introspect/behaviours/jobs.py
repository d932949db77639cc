"""The behaviours stage's entry points, called by the CLI and by the sweep alike.

``train_behaviours`` (staged cloning into a run folder; the algorithm is ``cloning.py``) and
``evaluate_behaviours`` (the learned heads drive every phase in the fixed order).
"""

from __future__ import annotations

from pathlib import Path

import torch

from introspect.behaviours.cloning import train_behaviours
from introspect.behaviours.config import BehaviourEvaluationConfig, CloningConfig
from introspect.behaviours.driver import HeadsDriver, HeadsLanes
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.env.config import LOCKSTEP_LANES
from introspect.env.lockstep import run_lockstep
from introspect.env.options import EnvOptions, check_behaviours_env
from introspect.env.runner import EpisodeResult, EpisodeRunner, make_env, run_episodes, summarize
from introspect.env.seeds import BEHAVIOUR_EVAL_STREAM, EpisodeSeed

__all__ = ["BehaviourEvaluationConfig", "CloningConfig", "evaluate_behaviours", "train_behaviours"]


def play_lockstep(policy: FrozenPolicy, config: BehaviourEvaluationConfig) -> list[EpisodeResult]:
    """The evaluation's episodes, in lockstep on ``LOCKSTEP_LANES`` environments."""
    lanes = min(LOCKSTEP_LANES, config.episodes)
    runners = [EpisodeRunner(make_env(EnvOptions.of(config)), config.noise, policy.approach_input_offset)
               for _ in range(lanes)]
    seeds = [EpisodeSeed.derive(config.seed, i, BEHAVIOUR_EVAL_STREAM) for i in range(config.episodes)]
    return run_lockstep(runners, HeadsLanes(policy, lanes), seeds)


def evaluate_behaviours(behaviours: ReactiveNet | str | Path | None, config: BehaviourEvaluationConfig,
                        progress: bool = False) -> dict[str, float | int | str]:
    """The learned heads drive all phases in the fixed order; success and time-outs.

    ``behaviours``: the network, or where to load it from (None: the shipped behaviours)."""
    config.validate()
    net = behaviours if isinstance(behaviours, ReactiveNet) else load_behaviours(behaviours)
    check_behaviours_env(net.env_options(), EnvOptions.of(config), config.cross_env)
    torch.set_num_threads(1)
    policy = FrozenPolicy(net)
    if config.sequential:
        runner = EpisodeRunner(make_env(EnvOptions.of(config)), config.noise, policy.approach_input_offset)
        results = run_episodes(runner, HeadsDriver(policy), config.episodes, config.seed,
                               BEHAVIOUR_EVAL_STREAM, progress=progress, desc="behaviours")
    else:
        results = play_lockstep(policy, config)
    return {**summarize(results), "seed": config.seed, "noise": config.noise, "goal": config.goal,
            "block_yaw": config.block_yaw}

"""What BBRL reads from a trained feature network (FE), and how freely a greedy actor-critic explores on it.

A greedy learner with no entropy term explores only through how much its argmax varies from episode to
episode. :func:`fe_diagnostics` measures, for one set of trained behaviours:

1. their success in the fixed order (approach, grasp, retract), as ``evaluate-behaviours`` plays it;
2. the FE's fc2 over the states of expert episodes: per-dimension spread, mean |fc2|, offset;
3. the decision contrasts: how far apart the mean fc2 of consecutive decision points are, raw and in
   units of each dimension's spread;
4. the **greedy variability** of each readout (raw fc2, fc2 centred, fc2 standardised, each with the
   statistics of these same episodes): over ``inits`` freshly initialised actor-critics, the share of
   (initialisation, decision point) pairs whose greedy choice is not the same in every episode. Input
   that is independent noise gives 1; a constant input gives 0;
5. optionally, the success of each of the 27 fixed behaviour sequences under the choreographer's phase
   commands: how many orders solve the task.

The expert drives every diagnostic episode (the FE only reads its inputs, as the runner feeds them).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from introspect.behaviours.io import load_behaviours
from introspect.behaviours.jobs import BehaviourEvaluationConfig, evaluate_behaviours
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.choreographer.actor_critic import ActorCritic
from introspect.choreographer.config import FEDiagnosticsConfig
from introspect.choreographer.readouts import FeatureReadout
from introspect.choreographer.train import ChoreographerDriver
from introspect.env import BEHAVIOURS
from introspect.env.expert import ExpertDriver
from introspect.env.runner import EpisodeRunner, make_env
from introspect.env.seeds import FE_DIAGNOSTICS_STREAM, FE_SEQUENCE_STREAM, EpisodeSeed
from introspect.records import JSONRecord

__all__ = ["FEDiagnostics", "FEDiagnosticsConfig", "fe_diagnostics", "greedy_variability"]

READOUTS = ("raw", "centred", "standardised")  # the inputs whose greedy variability is measured
@dataclass(frozen=True)
class FEDiagnostics(JSONRecord):
    """One FE's diagnostics (``introspect fe-diagnostics --json``). Contrasts are mean |difference| per
    dimension of the mean fc2 at two decision points; ``greedy_variability`` is keyed by readout."""

    behaviours: str
    fixed_order_success: float | None
    states: int
    fc2_std_per_dim: float
    fc2_mean_abs: float
    fc2_offset: float
    contrast: dict[str, float]
    contrast_standardised: dict[str, float]
    greedy_variability: dict[str, float]
    sequences_succeeding: dict[str, float] | None
    episodes: int
    inits: int
    seed: int


class _Observer(ExpertDriver):
    """The expert drives; the FE's fc2 is kept at every step and at every decision point."""

    def __init__(self, policy: FrozenPolicy):
        super().__init__()
        self.policy = policy
        self.states: list[np.ndarray] = []
        self.decisions: list[list[np.ndarray]] = []

    def start_episode(self, seed: EpisodeSeed) -> None:
        self.decisions.append([])

    def _fc2(self, net_input: np.ndarray) -> np.ndarray:
        return self.policy.feature_layers(torch.from_numpy(net_input.copy()))[1].numpy()

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        self.decisions[-1].append(self._fc2(net_input))

    def command(self, phase: int, net_input: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        self.states.append(self._fc2(net_input))
        return super().command(phase, net_input, obs, goal)


class _FixedSequence(ChoreographerDriver):
    """The choreographer's driver and phase commands, with a fixed choice at each decision point."""

    def __init__(self, policy: FrozenPolicy, sequence: tuple[int, ...], phase_commands: str):
        super().__init__(policy, FeatureReadout(), ActorCritic(FeatureReadout.d_in), "greedy", learn=False,
                         phase_commands=phase_commands)
        self.sequence = sequence

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        self.take(phase, self.sequence[phase])


def greedy_variability(inputs: np.ndarray, inits: int, seed: int, init: str = "reference") -> float:
    """The share of (initialisation, decision point) pairs whose greedy choice differs between episodes.

    Args:
        inputs: episodes × decision points × features, what the actor-critic reads at each decision.
        inits: how many actor-critics to initialise (seeds ``seed``, ``seed + 1``, ...).
        seed: the first initialisation's seed.
        init: the actor-critic's initialisation rule.

    Returns:
        A share in [0, 1]: 1 when every decision's argmax varies across episodes, 0 when none does. The
        LSTM state runs through each episode's decisions, as in training.
    """
    x = torch.as_tensor(np.asarray(inputs, dtype=np.float32))
    if x.ndim != 3 or x.shape[0] < 2 or x.shape[1] < 1:
        raise ValueError(f"inputs must be episodes × decision points × features with ≥ 2 episodes, got "
                         f"shape {tuple(x.shape)}")
    if inits < 1:
        raise ValueError(f"inits must be positive, got {inits}")
    n_ep, n_dec, d_in = x.shape
    varies = 0
    with torch.random.fork_rng(devices=[]), torch.no_grad():
        for i in range(inits):
            torch.manual_seed(seed + i)
            model = ActorCritic(d_in, init)
            h, c = torch.zeros(n_ep, model.lstm.hidden_size), torch.zeros(n_ep, model.lstm.hidden_size)
            for k in range(n_dec):  # every episode in one batch: the LSTM reads them independently
                h, c = model.lstm(x[:, k], (h, c))
                choices = model.actor(h).argmax(dim=1)
                varies += int(bool((choices != choices[0]).any()))
    return varies / (inits * n_dec)


def _readouts(decisions: np.ndarray, states: np.ndarray) -> dict[str, np.ndarray]:
    mean, std = states.mean(0), states.std(0)
    scale = np.where(std > 0, std, 1.0)
    return {"raw": decisions, "centred": decisions - mean, "standardised": (decisions - mean) / scale}


def fe_diagnostics(behaviours: ReactiveNet | str | Path | None, config: FEDiagnosticsConfig,
                   progress: Callable[[str], None] | None = None) -> FEDiagnostics:
    """Diagnose one set of trained behaviours' FE (the module docstring says what is measured).

    Args:
        behaviours: the network, or a trained-behaviours folder or file (None: the shipped ones).
        config: sizes and seeds.
        progress: called with the name of each step as it starts.

    Returns:
        The diagnostics as a record.
    """
    config.validate()
    say = progress or (lambda _: None)
    net = behaviours if isinstance(behaviours, ReactiveNet) else load_behaviours(behaviours)
    in_memory = isinstance(behaviours, ReactiveNet)
    name = "shipped" if behaviours is None else ("in memory" if in_memory else str(behaviours))
    torch.set_num_threads(1)
    policy = FrozenPolicy(net)
    fixed = None
    if config.fixed_order_episodes:
        say("fixed-order success")
        fixed = float(evaluate_behaviours(net, BehaviourEvaluationConfig(  # on the env they were cloned on
            episodes=config.fixed_order_episodes, seed=config.seed, goal=policy.env.goal,
            block_yaw=policy.env.block_yaw))["success"])
    say("fc2 on expert episodes")
    runner = EpisodeRunner(make_env(policy.env), 0.0, policy.approach_input_offset)  # where they were cloned
    observer = _Observer(policy)
    for i in range(config.episodes):
        runner.run(observer, EpisodeSeed.derive(config.seed, i, FE_DIAGNOSTICS_STREAM))
    states = np.stack(observer.states)
    complete = [d for d in observer.decisions if len(d) == len(BEHAVIOURS)]  # the expert always finishes
    decisions = np.stack([np.stack(d) for d in complete])
    mean_dec = decisions.mean(0)
    std = states.std(0)
    scale = np.where(std > 0, std, 1.0)
    pairs = {"approach-grasp": (0, 1), "grasp-retract": (1, 2)}
    say("greedy variability")
    variability = {k: greedy_variability(v, config.inits, config.seed, config.init)
                   for k, v in _readouts(decisions, states).items()}
    sequences = None
    if config.sequence_episodes:
        say("fixed behaviour sequences")
        sequences = {}
        for seq in itertools.product(range(len(BEHAVIOURS)), repeat=len(BEHAVIOURS)):
            driver = _FixedSequence(policy, seq, config.phase_commands)
            wins = sum(runner.run(driver, EpisodeSeed.derive(config.seed, i, FE_SEQUENCE_STREAM)).success
                       for i in range(config.sequence_episodes))
            if wins / config.sequence_episodes >= 0.5:
                sequences["-".join(map(str, seq))] = wins / config.sequence_episodes
    return FEDiagnostics(
        behaviours=name, fixed_order_success=fixed, states=len(states), fc2_std_per_dim=float(std.mean()),
        fc2_mean_abs=float(np.abs(states).mean()), fc2_offset=float(np.abs(states.mean(0)).mean()),
        contrast={k: float(np.abs(mean_dec[a] - mean_dec[b]).mean()) for k, (a, b) in pairs.items()},
        contrast_standardised={k: float(np.abs((mean_dec[a] - mean_dec[b]) / scale).mean())
                               for k, (a, b) in pairs.items()},
        greedy_variability=variability, sequences_succeeding=sequences, episodes=config.episodes,
        inits=config.inits, seed=config.seed)

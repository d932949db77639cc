"""How distinguishable are BBRL's decision points, and how hard is its choice? (docs/baseline.md)

For trained behaviours, on expert episodes (the expert drives, the FE only reads, as the runner feeds
it, the approach-input convention included):
* the FE's fc2 across states: per-dimension std, mean |fc2|;
* the mean fc2 at each decision point (start of approach, grasp, retract), and the mean absolute
  per-dimension difference between consecutive decision points (raw and standardised);
and, with the behaviours driving, the success of every fixed behaviour sequence (27 of them) under the
choreographer's phase commands: how many sequences solve the task is what the actor-critic has to find.

    python scripts/fe_contrast.py BEHAVIOURS_DIR [--episodes 20] [--sequence-episodes 20] [--json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy
from introspect.choreographer.actor_critic import ActorCritic
from introspect.choreographer.readouts import FeatureReadout
from introspect.choreographer.train import ChoreographerDriver
from introspect.env import BEHAVIOURS
from introspect.env.expert import ExpertDriver
from introspect.env.runner import EpisodeRunner, make_env
from introspect.env.seeds import EpisodeSeed
from script_main import Parser, positive_int, run_main, seed_int  # scripts/script_main.py, beside this script

SEED = 123


class Observer(ExpertDriver):
    """The expert drives; the FE's fc2 is kept at every decision point and every step."""

    def __init__(self, policy: FrozenPolicy):
        super().__init__()
        self.policy = policy
        self.decisions: list[list[np.ndarray]] = [[] for _ in BEHAVIOURS]
        self.states: list[np.ndarray] = []

    def _fc2(self, net_input: np.ndarray) -> np.ndarray:
        return self.policy.feature_layers(torch.from_numpy(net_input.copy()))[1].numpy()

    def start_phase(self, phase, net_input):
        self.decisions[phase].append(self._fc2(net_input))

    def command(self, phase, net_input, obs, goal):
        self.states.append(self._fc2(net_input))
        return super().command(phase, net_input, obs, goal)


class FixedSequence(ChoreographerDriver):
    """The choreographer's driver (its phase commands) with a fixed choice at each decision point."""

    def __init__(self, policy: FrozenPolicy, sequence: tuple[int, ...], phase_commands: str):
        super().__init__(policy, FeatureReadout(), ActorCritic(FeatureReadout.d_in), "greedy", learn=False,
                         phase_commands=phase_commands)
        self.sequence = sequence

    def start_phase(self, phase, net_input):
        self.take(phase, self.sequence[phase])


def contrasts(behaviours: str, episodes: int) -> dict:
    policy = FrozenPolicy(load_behaviours(behaviours))
    runner = EpisodeRunner(make_env(), 0.0, policy.approach_input_offset)
    obs = Observer(policy)
    for i in range(episodes):
        runner.run(obs, EpisodeSeed.derive(SEED, i))
    states = np.stack(obs.states)
    std = states.std(0)
    dec = [np.stack(d).mean(0) for d in obs.decisions]
    scale = np.where(std > 0, std, 1.0)
    pairs = {"approach-grasp": (0, 1), "grasp-retract": (1, 2)}
    return {
        "states": len(states), "fc2_std_per_dim": float(std.mean()), "fc2_mean_abs": float(np.abs(states).mean()),
        "contrast": {k: float(np.abs(dec[a] - dec[b]).mean()) for k, (a, b) in pairs.items()},
        "contrast_standardised": {k: float(np.abs((dec[a] - dec[b]) / scale).mean()) for k, (a, b) in pairs.items()},
        "approach_input_offset": policy.approach_input_offset,
    }


def sequences(behaviours: str, episodes: int, phase_commands: str) -> dict[str, float]:
    policy = FrozenPolicy(load_behaviours(behaviours))
    runner = EpisodeRunner(make_env(), 0.0, policy.approach_input_offset)
    out = {}
    for seq in itertools.product(range(len(BEHAVIOURS)), repeat=len(BEHAVIOURS)):
        driver = FixedSequence(policy, seq, phase_commands)
        wins = sum(runner.run(driver, EpisodeSeed.derive(SEED, i, 1)).success for i in range(episodes))
        out["-".join(map(str, seq))] = wins / episodes
    return out


def main() -> None:
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("behaviours")
    p.add_argument("--episodes", type=positive_int, default=20)
    p.add_argument("--sequence-episodes", type=seed_int, default=20, help="0 skips the sequences")
    p.add_argument("--phase-commands", default="reference", choices=("reference", "ours"))
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    torch.set_num_threads(1)
    res = {"behaviours": a.behaviours, **contrasts(a.behaviours, a.episodes)}
    if a.sequence_episodes:
        seqs = sequences(a.behaviours, a.sequence_episodes, a.phase_commands)
        res["phase_commands"] = a.phase_commands
        res["sequences_succeeding"] = {k: v for k, v in seqs.items() if v >= 0.5}
        res["sequence_success"] = seqs
    if a.json:
        print(json.dumps(res))
        return
    for k, v in res.items():
        if k != "sequence_success":
            print(f"{k}: {v}")


if __name__ == "__main__":
    sys.exit(run_main(main))

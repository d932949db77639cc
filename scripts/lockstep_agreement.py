"""How often lockstep and one-at-a-time play give the same episode outcome (docs/reproducibility.md).

    .venv/bin/python scripts/lockstep_agreement.py [--episodes 200] [--seed 123] [--noise 0 0.05 0.1]

The shipped behaviours drive every phase in the fixed order (``introspect evaluate-behaviours``), on the
same episode seeds, played both ways. Batched and one-row matmuls may differ in the last bits, and
contacts can amplify that: the share of episodes with the same outcome, and the success both ways.
"""

from __future__ import annotations

import json
import sys

import torch

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.jobs import BehaviourEvaluationConfig, play_lockstep
from introspect.behaviours.networks import FrozenPolicy
from introspect.env.runner import EpisodeRunner, make_env, run_episodes
from introspect.env.seeds import BEHAVIOUR_EVAL_STREAM
from script_main import (  # scripts/script_main.py, beside this script
    Parser,
    positive_int,
    run_main,
    seed_int,
    unit_float,
)


def main() -> None:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=positive_int, default=200)
    ap.add_argument("--seed", type=seed_int, default=123)
    ap.add_argument("--noise", type=unit_float, nargs="+", default=[0.0, 0.05, 0.1])
    a = ap.parse_args()
    torch.set_num_threads(1)
    policy = FrozenPolicy(load_behaviours())
    rows = []
    for noise in a.noise:
        config = BehaviourEvaluationConfig(episodes=a.episodes, seed=a.seed, noise=noise)
        together = play_lockstep(policy, config)
        runner = EpisodeRunner(make_env(), noise, policy.approach_input_offset)
        alone = run_episodes(runner, HeadsDriver(policy), a.episodes, a.seed, BEHAVIOUR_EVAL_STREAM)
        same_success = sum(x.success == y.success for x, y in zip(together, alone))
        same_outcome = sum((x.success, x.completed, x.phase_steps) == (y.success, y.completed, y.phase_steps)
                           for x, y in zip(together, alone))
        rows.append({"noise": noise, "episodes": a.episodes, "seed": a.seed,
                     "success_lockstep": sum(x.success for x in together) / a.episodes,
                     "success_sequential": sum(y.success for y in alone) / a.episodes,
                     "same_success": same_success / a.episodes,
                     "same_phases_and_success": same_outcome / a.episodes})
        print(json.dumps(rows[-1]), flush=True)


if __name__ == "__main__":
    sys.exit(run_main(main))

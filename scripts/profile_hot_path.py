"""Where a choreographer training step's time goes, in microseconds per env step.

    .venv/bin/python scripts/profile_hot_path.py [--variant bbrl] [--episodes 60]

Wraps the pieces of the real training loop (the runner, the env, the driver,
``a2c_update``) with timers and runs fresh-model training episodes, as
``introspect bench`` does. Timers cost ~0.3 us per call, so the sections add
up to a little more than an unwrapped run. Numbers vary with the machine's
load: compare sections within one run.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict

import mujoco
import torch

from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy
from introspect.choreographer import VARIANTS
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.train import ChoreographerDriver, a2c_update, make_learner
from introspect.env.runner import EPISODE_STEPS, EpisodeRunner, make_env
from introspect.env.seeds import EpisodeSeed
from introspect.introspection.vae import VAE
from script_main import Parser, positive_int, run_main  # scripts/script_main.py, beside this script


def main() -> None:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="bbrl", choices=VARIANTS)
    ap.add_argument("--episodes", type=positive_int, default=60)
    a = ap.parse_args()

    seconds: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)

    def timed(obj, name: str, key: str) -> None:
        inner = getattr(obj, name)

        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            out = inner(*args, **kwargs)
            seconds[key] += time.perf_counter() - t
            calls[key] += 1
            return out

        setattr(obj, name, wrapper)

    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = ChoreographerConfig(variant=a.variant)
    readout, model, params, opt = make_learner(config, VAE() if a.variant != "bbrl" else None)
    driver = ChoreographerDriver(FrozenPolicy(load_behaviours()), readout, model, "greedy", learn=True)
    env = make_env()
    model_, data, substeps = env.model, env.data, env.n_substeps

    def physics(action):
        t = time.perf_counter()
        mujoco.mj_step(model_, data, nstep=substeps)
        seconds["physics (mj_step)"] += time.perf_counter() - t

    env._mujoco_step = physics
    for obj, name, key in [
        (env, "fast_step", "env step (incl. physics)"), (env, "_write_obs", "  observation"),
        (env, "_set_action", "  action"), (env, "reset", "env reset"), (driver, "command", "frozen heads (command)"),
        (driver, "start_phase", "decisions (start_phase)"), (driver, "start_episode", "driver start_episode"),
    ]:
        timed(obj, name, key)
    runner = EpisodeRunner(env, 0.0)
    timed(runner, "_observe", "network input (noise)")

    t0 = time.perf_counter()
    for i in range(a.episodes):
        t = time.perf_counter()
        seed = EpisodeSeed.derive(0, i)
        seconds["seed derivation"] += time.perf_counter() - t
        t = time.perf_counter()
        runner.run(driver, seed)
        seconds["episode (runner.run)"] += time.perf_counter() - t
        t = time.perf_counter()
        a2c_update(config, driver, params, opt)
        seconds["A2C update"] += time.perf_counter() - t
    total = time.perf_counter() - t0
    steps = a.episodes * EPISODE_STEPS
    phys = seconds["physics (mj_step)"]
    print(f"{a.variant}, {a.episodes} episodes: {total / steps * 1e6:.1f} us/step in all, physics "
          f"{phys / steps * 1e6:.1f} -> ratio to own physics {phys / total:.3f}")
    for key, s in sorted(seconds.items(), key=lambda kv: -kv[1]):
        per_call = f"{s / calls[key] * 1e6:8.1f} us/call" if calls[key] else ""
        print(f"  {key:28s} {s / steps * 1e6:8.1f} us/step  {per_call}")


if __name__ == "__main__":
    sys.exit(run_main(main))

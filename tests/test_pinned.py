"""Pinned numbers of short runs: a speed-up of the hot path must not change any result.

These hashes hold on this project's machines (x86_64, torch 2.13.0 CPU, mujoco 3.11.0, one
torch thread). If an intended change of behaviour moves them, update them in the same commit.
"""

import hashlib

import numpy as np
import torch

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy
from introspect.choreographer.train import ChoreographerConfig, train_choreographer
from introspect.env.expert import ExpertDriver
from introspect.env.runner import EpisodeRunner, EpisodeSeed


def _trace(env, driver):
    acc = []
    runner = EpisodeRunner(env, 0.05)
    res = runner.run(driver, EpisodeSeed.derive(11, 0),
                     on_step=lambda rec: acc.append(np.concatenate([rec.obs, rec.command, rec.net_input])))
    return hashlib.sha256(np.array(acc).tobytes()).hexdigest()[:16], res.success, res.phase_steps


def test_expert_and_heads_episodes_are_pinned(env):
    torch.set_num_threads(1)
    assert _trace(env, ExpertDriver()) == ("f4258687549c92ac", True, [11, 11, 19])
    assert _trace(env, HeadsDriver(FrozenPolicy(load_behaviours()))) == ("ba7e122985605807", True, [13, 12, 18])


def test_choreographer_run_is_pinned(tmp_path):
    torch.set_num_threads(1)
    cfg = ChoreographerConfig(variant="bbrl", episodes=6, eval_every=3, eval_episodes=2, seed=5)
    train_choreographer(cfg, tmp_path, load_behaviours(), progress=False, provenance={"behaviours": None, "vae": None})
    assert (tmp_path / "train.csv").read_text().splitlines()[1:] == [
        "1,-1,0,0.00370557,,,1",
        "2,-1,0,0.128399,,,1",
        "3,-1,0,0.0598619,,,2",
        "4,-1,0,-0.0369836,,,2",
        "5,-1,0,0.104203,,,1",
        "6,-1,0,0.0562934,,,2",
    ]

"""Learned heads as drivers of the episode runner."""

from __future__ import annotations

import numpy as np
import torch

from introspect.behaviours.networks import FrozenPolicy
from introspect.env.runner import DriverBase, EpisodeSeed


class HeadsDriver(DriverBase):
    """Each phase is driven by a learned head: by default the phase's own (the fixed order).

    ``behaviour_for_phase`` is what the choreographer changes: it sets
    ``self.behaviour`` at every decision point.
    """

    def __init__(self, policy: FrozenPolicy):
        self.policy = policy
        self.gen = torch.Generator()
        self.behaviour = 0
        self.turns = True  # False: the grasp head drives xyz only in this phase (its yaw command is dropped)
        self._out = np.zeros(4, dtype=np.float32)

    def start_episode(self, seed: EpisodeSeed) -> None:
        self.gen.manual_seed(seed.policy)

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        self.behaviour = phase

    def command(self, phase, net_input, obs, goal):
        action = self.policy.action(self.behaviour, net_input, self.gen)
        if action.shape[0] == 4 and self.turns:  # the grasp head: xyz and the wrist's yaw
            return action
        out = self._out  # approach and retract heads (or a grasp head that may not turn): xyz, out[3] stays 0
        out[:3] = action[:3]
        return out

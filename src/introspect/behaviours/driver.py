"""Learned heads as drivers of the episode runner."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from introspect.behaviours.networks import FrozenPolicy
from introspect.env.fetch_rot import NET_INPUT_DIM
from introspect.env.runner import CommandRequest, Decision, DriverBase
from introspect.env.seeds import EpisodeSeed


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

    def command(self, phase: int, net_input: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        action = self.policy.action(self.behaviour, net_input, self.gen)
        if action.shape[0] == 4 and self.turns:  # the grasp head: xyz and the wrist's yaw
            return action
        out = self._out  # approach and retract heads (or a grasp head that may not turn): xyz, out[3] stays 0
        out[:3] = action[:3]
        return out


class HeadsLanes:
    """:class:`HeadsDriver` for many episodes in lockstep (``run_lockstep``): each lane keeps its own
    generator, behaviour and yaw rule; one batched forward of the frozen FE and all heads answers
    every lane's command. ``lane_driver`` builds a lane's driver (default :class:`HeadsDriver`)."""

    def __init__(self, policy: FrozenPolicy, lanes: int,
                 lane_driver: Callable[[FrozenPolicy], HeadsDriver] = HeadsDriver):
        self.policy = policy
        # Sequence: a subclass's lane_driver builds a subclass of HeadsDriver, and says so (covariant)
        self.lanes: Sequence[HeadsDriver] = [lane_driver(policy) for _ in range(lanes)]
        self._eps = torch.zeros(lanes, 4)  # row i: lane i's draws (its own generator, as HeadsDriver draws)
        self._eps_views = [[self._eps[i, :d] for d in range(5)] for i in range(lanes)]  # views made once
        self._inputs = np.zeros((lanes, NET_INPUT_DIM), dtype=np.float32)
        self._behaviours = np.zeros(lanes, dtype=np.int64)
        self._out = np.zeros((lanes, 4), dtype=np.float32)

    def lane(self, index: int) -> HeadsDriver:
        return self.lanes[index]

    def decide(self, lanes: list[int], requests: list[Decision]) -> None:
        for lane, request in zip(lanes, requests):
            self.lanes[lane].start_phase(*request)

    def commands(self, lanes: list[int], requests: list[CommandRequest]) -> np.ndarray:
        n = len(lanes)
        inputs, out, behaviours = self._inputs[:n], self._out[:n], self._behaviours[:n]
        dims, eps_views = self.policy.dims, self._eps_views
        still = []  # rows of grasp heads that may not turn here: their yaw is dropped
        for k, lane in enumerate(lanes):
            driver = self.lanes[lane]
            b = behaviours[k] = driver.behaviour
            inputs[k] = requests[k].net_input
            eps_views[lane][dims[b]].normal_(generator=driver.gen)  # what torch.randn(d, generator) draws
            if not driver.turns:
                still.append(k)
        eps = self._eps.numpy()
        if n < len(self.lanes) or lanes[-1] != n - 1:  # not every lane, in order: gather the rows
            eps = eps[lanes]
        self.policy.batch_actions(behaviours, inputs, eps, out)
        if still:
            out[still, 3] = 0.0
        return out

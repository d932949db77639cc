"""Monitored episodes: the one episode runner, a driver that records each driven step's input and the
FE's activations on it, and the controller that picks the heads (the fixed order or a trained run's)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.networks import ACTIVATION_DIM, FrozenPolicy, activation_vector
from introspect.env import BEHAVIOURS
from introspect.env.fetch_rot import NET_INPUT_DIM
from introspect.env.runner import Driver, EpisodeResult, EpisodeRunner, make_env
from introspect.env.seeds import EpisodeSeed
from introspect.introspection.vae import VAE
from introspect.monitor.records import DECISIONS, NOT_REACHED, InternalStateTrace, MonitorProvenance, MonitorRecord
from introspect.monitor.trace import internal_state_trace


class MonitorDriver:
    """Wraps the controller's driver: at every driven step it keeps the (noisy) network input and the FE's
    activation vector on it, at every decision point the step it came at."""

    def __init__(self, inner: HeadsDriver, policy: FrozenPolicy):
        self.inner, self.policy = inner, policy
        self.gripper, self.decides_after_timeout = inner.gripper, inner.decides_after_timeout
        self.inputs: list[np.ndarray] = []
        self.activations: list[np.ndarray] = []
        self.rows: list[tuple[int, int, int, int]] = []  # (episode, step, phase, behaviour)
        self.decisions: list[list[int]] = []
        self.outcomes: list[bool] = []
        self.timeouts: list[int] = []
        self.episode, self.step = -1, 0

    def start_episode(self, seed: EpisodeSeed) -> None:
        self.episode += 1
        self.step = 0
        self.decisions.append([NOT_REACHED] * DECISIONS)
        self.inner.start_episode(seed)

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        self.decisions[-1][phase] = self.step
        self.inner.start_phase(phase, net_input)

    def command(self, phase: int, net_input: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        fc1, fc2 = self.policy.feature_layers(torch.from_numpy(net_input))  # the kernels the heads run
        self.inputs.append(net_input.copy())
        self.activations.append(activation_vector(fc1, fc2).numpy().copy())
        self.rows.append((self.episode, self.step, phase, self.inner.behaviour))
        self.step += 1
        return self.inner.command(phase, net_input, obs, goal)

    def end_phase(self, phase: int, completed: bool) -> None:
        self.inner.end_phase(phase, completed)

    def end_episode(self, result: EpisodeResult) -> None:
        # a decision taken after a time-out (the reference's rule) ran no phase: it was never reached
        for phase in range(len(result.completed), DECISIONS):
            self.decisions[-1][phase] = NOT_REACHED
        self.outcomes.append(bool(result.success))
        self.timeouts.append(NOT_REACHED if result.timed_out_in is None else BEHAVIOURS.index(result.timed_out_in))
        self.inner.end_episode(result)


def play_monitored(policy: FrozenPolicy, controller: HeadsDriver, vae: VAE, provenance: MonitorProvenance,
                   on_episode: Callable[[int], None] | None = None) -> MonitorRecord:
    """Play ``provenance.episodes`` episodes at ``provenance.noise``, seeds derived from ``provenance.seed`` on
    its stream, ``controller`` picking the heads; return every driven step's input, activations and the VAE's
    reading of them. Deterministic: the same arguments give the same record."""
    torch.set_num_threads(1)
    runner = EpisodeRunner(make_env(provenance.env()), provenance.noise, policy.approach_input_offset)
    driver = MonitorDriver(controller, policy)
    play: Driver = driver
    for i in range(provenance.episodes):
        runner.run(play, EpisodeSeed.derive(provenance.seed, i, provenance.stream))
        if on_episode is not None:
            on_episode(i)
    inputs = np.array(driver.inputs, dtype=np.float32).reshape(-1, NET_INPUT_DIM)
    acts = np.array(driver.activations, dtype=np.float32).reshape(-1, ACTIVATION_DIM)
    rows = np.array(driver.rows, dtype=np.int64).reshape(-1, 4)
    state: InternalStateTrace = internal_state_trace(vae, acts)
    return MonitorRecord(net_input=inputs, activations=acts, state=state, phase=rows[:, 2], step=rows[:, 1],
                         episode=rows[:, 0], behaviour=rows[:, 3], success=np.array(driver.outcomes, dtype=bool),
                         decision_steps=np.array(driver.decisions, dtype=np.int64).reshape(-1, DECISIONS),
                         timeout_phase=np.array(driver.timeouts, dtype=np.int64),
                         provenance=provenance)

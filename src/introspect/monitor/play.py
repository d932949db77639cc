"""Monitored episodes: the one episode runner, a driver that records each driven step's input and the
FE's activations on it, and the controller that picks the heads (the fixed order or a trained run's)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.networks import ACTIVATION_DIM, FrozenPolicy, activation_vector
from introspect.choreographer import INTERNAL_STATE_VARIANTS
from introspect.choreographer.actor_critic import ActorCritic
from introspect.choreographer.readouts import make_readout
from introspect.choreographer.train import ChoreographerConfig, ChoreographerDriver
from introspect.env import BEHAVIOURS
from introspect.env.fetch_rot import NET_INPUT_DIM
from introspect.env.runner import Driver, EpisodeResult, EpisodeRunner, EpisodeSeed, make_env
from introspect.errors import UsageError
from introspect.fileio import safe_torch_load
from introspect.introspection.io import fe_vae_problem
from introspect.introspection.records import VaeInfo
from introspect.introspection.vae import VAE, load_vae
from introspect.monitor.records import DECISIONS, NOT_REACHED, InternalStateTrace, MonitorProvenance, MonitorRecord
from introspect.monitor.trace import internal_state_trace
from introspect.rundir import MODEL_FILE

# The EpisodeSeed stream of monitored episodes: apart from every stream env/runner.py names (0 to 12), so a
# monitored episode is never one the behaviours, a VAE or a choreographer was trained or evaluated on.
MONITOR_STREAM = 13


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


def run_driver(run_dir: Path, run: ChoreographerConfig, policy: FrozenPolicy) -> ChoreographerDriver:
    """The greedy actor-critic of the finished run in ``run_dir`` (its config ``run``), as it was trained:
    its readout (its own fine-tuned encoder), its phase commands and its rule after a time-out."""
    ck = safe_torch_load(run_dir / MODEL_FILE, "choreographer model")
    if not isinstance(ck, dict) or not {"model", "readout"} <= set(ck):
        raise UsageError(f"{run_dir} is not a finished train-choreographer run ({MODEL_FILE})")
    encoder: VAE | None = None
    if run.variant == "bbrl_scaled" or run.fc2_centre:  # only the VAE's statistics, which the readout carries
        encoder = VAE()
    elif run.variant in INTERNAL_STATE_VARIANTS:
        enc_state = {k[len("encoder."):]: v for k, v in ck["readout"].items() if k.startswith("encoder.")}
        try:
            encoder = load_vae(enc_state)
        except (ValueError, TypeError) as exc:
            raise UsageError(f"{run_dir / MODEL_FILE}: {exc}") from None
        problem = fe_vae_problem(VaeInfo(), encoder)
        if problem is not None:
            raise UsageError(f"{run_dir / MODEL_FILE}: its encoder {problem}")
    readout = make_readout(run.variant, encoder, fc2_gain=run.fc2_gain, fc2_centre=run.fc2_centre)
    model = ActorCritic(readout.d_in, run.init)
    try:
        model.load_state_dict(ck["model"])
        readout.load_state_dict(ck["readout"])
    except (RuntimeError, KeyError) as exc:
        raise UsageError(f"{run_dir / MODEL_FILE} does not match variant {run.variant}: "
                         f"{str(exc).splitlines()[0][:160]}") from None
    return ChoreographerDriver(policy, readout, model, "greedy", learn=False,
                               decides_after_timeout=run.timeout_decisions == "reference",
                               phase_commands=run.phase_commands)


def play_monitored(policy: FrozenPolicy, controller: HeadsDriver, vae: VAE, provenance: MonitorProvenance,
                   on_episode: Callable[[int], None] | None = None) -> MonitorRecord:
    """Play ``provenance.episodes`` episodes at ``provenance.noise``, seeds derived from ``provenance.seed`` on
    its stream, ``controller`` picking the heads; return every driven step's input, activations and the VAE's
    reading of them. Deterministic: the same arguments give the same record."""
    torch.set_num_threads(1)
    runner = EpisodeRunner(make_env(), provenance.noise, policy.approach_input_offset)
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

"""The one episode runner every stage uses (protocol §3).

An episode lasts ``EPISODE_STEPS`` steps and runs approach -> grasp -> retract
-> hold. Each phase ends on its own test on the *true* state; if the step limit
comes first the episode times out there. Who produces the xyz (and yaw)
command in a phase is a :class:`Driver`: the expert, a learned head, a learner
being cloned, or the head the choreographer picked. The gripper command always
follows the phase.

Cloning, recording, choreographer training, evaluation and video differ only
in the driver they pass (and in the ``on_step`` observer).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, cast

import numpy as np
from tqdm import tqdm

from introspect.env import BEHAVIOURS, PHASES
from introspect.env.fetch_rot import GOAL_DIM, NET_INPUT_DIM, OBS_DIM, FetchPickAndPlaceRotEnv
from introspect.env.options import GYMNASIUM, EnvOptions
from introspect.env.seeds import EpisodeSeed

APPROACH, GRASP, RETRACT, HOLD = range(len(PHASES))
EPISODE_STEPS = 50
GRIPPER = (0.05, -0.02, -0.01, -0.01)  # open while approaching, then close and keep closed (the expert's)
# The reference closes at -0.01 in the grasp phase of its choreographer's episodes and of its grasp and
# retract cloning stages' (at -0.02 only in its approach stage's): a driver's ``gripper`` (4 commands, one
# per phase) sets the phases' gripper commands.
REFERENCE_GRIPPER = (0.05, -0.01, -0.01, -0.01)
TOLERANCE = (0.015, 0.005, 0.01)  # a phase ends when its target's norm falls below this
APPROACH_HOVER = np.array([0.0, 0.0, 0.03])  # approach aims 3 cm above the block
REL_Z = 8  # the observation's relative z (block - gripper), the entry the hover offset moves
NOISE_STD = 0.1  # protocol §2: the network input gets level * N(0, 0.1)


def phase_target(phase: int, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The target vector ``t`` of a phase, from the true observation (protocol §3 table)."""
    if phase == APPROACH:
        return obs[6:9] + APPROACH_HOVER
    if phase == GRASP:
        return obs[6:9]
    if phase == RETRACT:
        return goal - obs[3:6]
    raise ValueError(f"phase {phase} has no target")


class Decision(NamedTuple):
    """What a playing episode (EpisodeRunner.play) asks at the start of a driven phase."""

    phase: int
    net_input: np.ndarray


class CommandRequest(NamedTuple):
    """What a playing episode asks at each step of a driven phase: that step's command."""

    phase: int
    net_input: np.ndarray  # the (noisy) network input
    obs: np.ndarray  # the true state
    goal: np.ndarray


Request = Decision | CommandRequest
Play = Generator[Request, "np.ndarray | None", "EpisodeResult"]  # an episode: requests out, commands in


class Driver(Protocol):
    """Who produces the command in each phase. Every method but ``command`` may be a no-op
    (:class:`DriverBase` has the no-ops and the attributes' defaults)."""

    gripper: tuple[float, ...]  # the gripper command of each phase (``GRIPPER``)
    # True: also ``start_phase``/``end_phase(phase, False)`` for the driven phases a time-out left
    # unrun (no steps; the reference choreographer's rule)
    decides_after_timeout: bool

    def start_episode(self, seed: EpisodeSeed) -> None:
        """Called after reset, before the first phase."""

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        """A decision point: the start of approach, grasp or retract."""

    def command(self, phase: int, net_input: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``[dx, dy, dz, dyaw]`` in [-1, 1] for this step. ``obs``/``goal`` are the true state."""
        ...

    def end_phase(self, phase: int, completed: bool) -> None:
        """The phase ended on its test (``completed``) or on the step limit."""

    def end_episode(self, result: EpisodeResult) -> None:
        """The episode's outcome, after the last step."""


class DriverBase:
    """No-op implementations of the optional :class:`Driver` methods, and its attributes' defaults."""

    gripper: tuple[float, ...] = GRIPPER
    decides_after_timeout: bool = False

    def start_episode(self, seed: EpisodeSeed) -> None:
        pass

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        pass

    def end_phase(self, phase: int, completed: bool) -> None:
        pass

    def end_episode(self, result: EpisodeResult) -> None:
        pass


@dataclass
class StepRecord:
    """What the ``on_step`` observer sees after each step (arrays are reused: copy to keep)."""

    step: int
    phase: int
    net_input: np.ndarray  # the (noisy) network input the command was computed from
    command: np.ndarray  # [dx, dy, dz, dyaw]
    obs: np.ndarray  # true observation after the step


@dataclass
class EpisodeResult:
    """How an episode ended: success, which driven phases completed, each phase's steps, the steps in all."""

    success: bool
    completed: list[bool] = field(default_factory=list)  # approach, grasp, retract outcomes reached
    phase_steps: list[int] = field(default_factory=list)
    steps: int = 0

    @property
    def timed_out_in(self) -> str | None:
        """The phase the step limit ended, if a driven phase did not complete."""
        for phase, ok in enumerate(self.completed):
            if not ok:
                return PHASES[phase]
        return None


class EpisodeRunner:
    """Runs 50-step, four-phase episodes on one environment with any driver."""

    def __init__(self, env: FetchPickAndPlaceRotEnv, noise_level: float = 0.0, approach_input_offset: float = 0.0):
        """``approach_input_offset``: added to the network input's relative z (``obs[8]``) after every
        approach-phase step, before the noise (the reference's in-place hover edit; the behaviours'
        ``FrozenPolicy.approach_input_offset`` says what they were trained on). The reset observation,
        and so the first decision, is unedited; the last approach input (the second decision's, and the
        first grasp step's) is edited, as in the reference."""
        if not 0.0 <= noise_level <= 1.0:
            raise ValueError(f"noise level must be in [0, 1], got {noise_level}")
        self.env = env
        self.noise_level = float(noise_level)
        self.approach_input_offset = np.float32(approach_input_offset)
        self._action = np.zeros(5, dtype=np.float32)
        self._net_input = np.zeros(NET_INPUT_DIM, dtype=np.float32)
        self._noise = np.random.default_rng(0)

    def _observe(self, obs: np.ndarray, goal: np.ndarray, phase: int = HOLD) -> np.ndarray:
        """The network input: observation ⊕ goal, plus noise (in a buffer reused every step)."""
        x = self._net_input
        x[:OBS_DIM] = obs
        if phase == APPROACH and self.approach_input_offset:
            x[REL_Z] += self.approach_input_offset
        if self.noise_level > 0.0:
            # Only what the networks see is noisy; phase tests and the expert use obs/goal.
            x[OBS_DIM : OBS_DIM + GOAL_DIM] = goal
            x += (self.noise_level * self._noise.normal(0.0, NOISE_STD, NET_INPUT_DIM)).astype(np.float32)
        return x

    def run(
        self,
        driver: Driver,
        seed: EpisodeSeed,
        on_step: Callable[[StepRecord], None] | None = None,
    ) -> EpisodeResult:
        """Play one episode, ``driver`` answering its decisions and commands."""
        play = self.play(driver, seed, on_step)
        request = next(play)
        try:
            while True:
                if type(request) is CommandRequest:
                    request = play.send(driver.command(*request))
                else:
                    driver.start_phase(*request)
                    request = next(play)
        except StopIteration as end:
            return end.value

    def play(
        self,
        driver: Driver,
        seed: EpisodeSeed,
        on_step: Callable[[StepRecord], None] | None = None,
    ) -> Play:
        """The episode as a generator: it yields a :class:`Decision` at each decision point and a
        :class:`CommandRequest` for each step's command, which the caller sends back;
        it returns the :class:`EpisodeResult`. :meth:`run` answers with ``driver``; :func:`run_lockstep`
        answers many episodes' requests at once. ``driver``'s other methods (``start_episode``,
        ``end_phase``, ``end_episode``) are called here. The yielded arrays are overwritten by the next step."""
        env = self.env
        obs_dict, _ = env.reset(seed=seed.env)
        self._noise = np.random.default_rng(seed.noise)
        obs, goal = obs_dict["observation"], env.goal  # the goal is fixed for the episode
        self._net_input[OBS_DIM : OBS_DIM + GOAL_DIM] = goal  # (without noise, written only here)
        net_input = self._observe(obs, goal)
        driver.start_episode(seed)
        result = EpisodeResult(success=False)
        step = 0
        act = self._action
        skipped = HOLD  # the first driven phase the step limit left unrun (HOLD: none)
        gripper = driver.gripper
        for phase in range(HOLD + 1):
            if step >= EPISODE_STEPS and phase < HOLD:
                skipped = phase  # the previous phase used the last step: no step is left for this one
                break
            if phase < HOLD:
                yield Decision(phase, net_input)
            start, done = step, phase == HOLD
            act[3] = gripper[phase]
            if phase == HOLD:
                cmd: np.ndarray = _HOLD_COMMAND
                act[:3] = 0.0
                act[4] = 0.0
            while step < EPISODE_STEPS:
                if phase < HOLD:
                    t = phase_target(phase, obs, goal)
                    if math.sqrt(t.dot(t)) < TOLERANCE[phase]:  # np.linalg.norm's own formula, minus its overhead
                        done = True
                        break
                    cmd = cast(np.ndarray, (yield CommandRequest(phase, net_input, obs, goal)))  # sent back
                    act[:3] = cmd[:3]
                    act[4] = cmd[3]
                obs = env.fast_step(act)
                step += 1
                net_input = self._observe(obs, goal, phase)
                if on_step is not None:
                    on_step(StepRecord(step, phase, net_input, cmd, obs))
            if phase < HOLD:
                result.completed.append(done)
                result.phase_steps.append(step - start)
                driver.end_phase(phase, done)
                if not done:
                    skipped = phase + 1
                    break
        if driver.decides_after_timeout:
            # The reference's choreographer: after a time-out it still takes the remaining decisions
            # (on the last network input; no step is run), each of those phases counting as not completed.
            for phase in range(skipped, HOLD):
                yield Decision(phase, net_input)
                driver.end_phase(phase, False)
        result.steps = step
        result.success = env.is_success()  # success is the env's test at the last step
        driver.end_episode(result)
        return result


_HOLD_COMMAND = np.zeros(4, dtype=np.float32)


def make_env(options: EnvOptions = GYMNASIUM, **kwargs: Any) -> FetchPickAndPlaceRotEnv:  # kwargs: the env's
    """The bare environment (no Gymnasium wrappers: the runner enforces the 50-step limit)."""
    return FetchPickAndPlaceRotEnv(goal=options.goal, block_yaw=options.block_yaw, **kwargs)


def run_episodes(
    runner: EpisodeRunner,
    driver: Driver,
    episodes: int,
    seed: int,
    stream: int = 0,
    progress: bool = False,
    desc: str = "episodes",
) -> list[EpisodeResult]:
    """Run ``episodes`` episodes with seeds derived from ``(seed, stream, index)``."""

    results: list[EpisodeResult] = []
    bar = tqdm(range(episodes), desc=desc, disable=not progress, leave=False, dynamic_ncols=True)
    for i in bar:
        results.append(runner.run(driver, EpisodeSeed.derive(seed, i, stream)))
        if progress and (i % 10 == 9 or i == episodes - 1):
            bar.set_postfix(success=f"{sum(r.success for r in results) / len(results):.2f}")
    return results


def summarize(results: list[EpisodeResult]) -> dict[str, float | int]:
    """Success fraction and where episodes timed out."""
    n = len(results)
    out: dict[str, float | int] = {"episodes": n, "success": sum(r.success for r in results) / n}
    for phase in BEHAVIOURS:
        out[f"timeout_{phase}"] = sum(r.timed_out_in == phase for r in results) / n
    return out

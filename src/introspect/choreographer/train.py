"""Training the choreographer (protocol §5), top to bottom.

Per episode: three decision points (start of approach, grasp, retract); at each
the actor-critic reads the frozen FE through a readout and picks the head that
drives the phase. Rewards: +1/-1 for the approach and grasp phases completing,
+1/-1 for success at the end. After a time-out no more steps are run, but (as in
the reference) the remaining decisions are still taken, each rewarded -1 for its
phase and the last ±1 for success: every episode trains all three decision
points. One A2C update per episode. Greedy evaluation on fixed evaluation seeds every ``eval_every``
episodes; a checkpoint at every evaluation makes a killed run resume to the
same numbers.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from introspect.behaviours.driver import HeadsDriver, HeadsLanes
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.choreographer.actor_critic import ActorCritic, a2c_losses
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.readouts import Readout, make_readout
from introspect.choreographer.records import (
    EVAL_HEADER,
    TRAIN_HEADER,
    Provenance,
    RunResult,
    read_run_result,
    run_identity,
)
from introspect.choreographer.reward import outcome_reward, phase_reward
from introspect.env import BEHAVIOURS
from introspect.env.config import LOCKSTEP_LANES
from introspect.env.fetch_rot import FetchPickAndPlaceRotEnv
from introspect.env.lockstep import run_lockstep
from introspect.env.options import EnvOptions
from introspect.env.runner import (
    GRASP,
    REFERENCE_GRIPPER,
    RETRACT,
    Decision,
    EpisodeResult,
    EpisodeRunner,
    make_env,
)
from introspect.env.seeds import CHOREOGRAPHER_TRAIN_STREAM, EVAL_SEED, EVAL_STREAM, EpisodeSeed
from introspect.errors import NumericalFault, UsageError
from introspect.fileio import atomic_torch_save, atomic_write_csv
from introspect.introspection.vae import VAE
from introspect.machine import machine_info
from introspect.rundir import (
    CHECKPOINT_ERRORS,
    EVAL_CSV,
    MODEL_FILE,
    TB_DIR,
    TRAIN_CSV,
    RunDir,
    checkpoint_mismatch,
)
from introspect.tblog import TensorBoardLog

CKPT_KEYS = ("model", "readout", "optimizer", "torch_rng", "episode", "train", "eval")


class ChoreographerDriver(HeadsDriver):
    """At each decision point the actor-critic picks the head that drives the phase."""

    def __init__(self, policy: FrozenPolicy, readout: Readout, model: ActorCritic, selection: str, learn: bool,
                 entropy: bool = False, decides_after_timeout: bool = True, phase_commands: str = "reference"):
        super().__init__(policy)
        self.decides_after_timeout = decides_after_timeout  # the runner then visits the phases left unrun
        self.reference_commands = phase_commands == "reference"
        if self.reference_commands:  # the runner reads it: the gripper command of each phase
            self.gripper = REFERENCE_GRIPPER
        self.readout, self.model = readout, model
        self.selection, self.learn = selection, learn
        self.keep_entropy = entropy  # only an entropy bonus needs each decision's entropy (and its graph)
        self.choice_gen = torch.Generator()

    def start_episode(self, seed: EpisodeSeed) -> None:
        super().start_episode(seed)
        self.choice_gen.manual_seed(seed.policy + 1)
        self.state = self.model.initial_state()
        self.values: list[torch.Tensor] = []
        self.log_probs: list[torch.Tensor] = []
        self.entropies: list[torch.Tensor] = []
        self.rewards: list[float] = []
        self.choices: list[int] = []

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        fc1, fc2 = self.policy.feature_layers(torch.from_numpy(net_input))
        with torch.set_grad_enabled(self.learn):
            x = self.readout(fc1, fc2, self.choice_gen)
            value, logits, self.state = self.model(x, self.state)
            log_p = F.log_softmax(logits, dim=-1)
        if self.selection == "sample":
            choice = int(torch.multinomial(log_p.detach().exp(), 1, generator=self.choice_gen))
        else:
            choice = int(logits.argmax())
        self.take(phase, choice)
        self.values.append(value)
        self.log_probs.append(log_p[choice])
        if self.keep_entropy:
            self.entropies.append(-(log_p.exp() * log_p).sum())

    def take(self, phase: int, choice: int) -> None:
        """The head ``choice`` drives ``phase``: the one place a decision becomes the phase's driver."""
        self.behaviour = choice
        # the reference turns the wrist only with the grasp head in the grasp phase (decided once per phase)
        self.turns = not self.reference_commands or phase == GRASP
        self.choices.append(choice)

    def end_phase(self, phase: int, completed: bool) -> None:
        if phase < RETRACT:  # approach and grasp: did the phase finish before the step limit?
            self.rewards.append(phase_reward(completed))

    def end_episode(self, result: EpisodeResult) -> None:
        # the retract decision was made (always, by the reference rule): the outcome
        if len(self.choices) == len(BEHAVIOURS):
            self.rewards.append(outcome_reward(result.success))


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def make_learner(
    config: ChoreographerConfig, encoder: VAE | None
) -> tuple[Readout, ActorCritic, list[torch.nn.Parameter], torch.optim.Optimizer]:
    """Readout, actor-critic, their parameters and the Adam optimizer over all of them."""
    readout = make_readout(config.variant, encoder, fc2_gain=config.fc2_gain, fc2_centre=config.fc2_centre)
    model = ActorCritic(readout.d_in, config.init)
    params = list(model.parameters()) + list(readout.parameters())
    # foreach: the per-tensor loop's arithmetic in fewer calls (the pinned runs are bit-identical).
    return readout, model, params, torch.optim.Adam(params, lr=config.lr, foreach=True)


class UpdateLosses(NamedTuple):
    total: torch.Tensor  # what was minimised: policy + value_coef * value (- entropy bonus)
    policy: torch.Tensor
    value: torch.Tensor


def a2c_update(
    config: ChoreographerConfig, driver: ChoreographerDriver, params: list[torch.nn.Parameter],
    opt: torch.optim.Optimizer,
) -> UpdateLosses:
    """One A2C step on the episode the driver just ran; returns its losses (non-finite total: no step)."""
    policy_loss, value_loss = a2c_losses(driver.rewards, driver.values, driver.log_probs, config.gamma, config.tau)
    loss = policy_loss + config.value_coef * value_loss
    if config.entropy_coef:
        if not driver.keep_entropy:
            raise ValueError("an entropy bonus needs a ChoreographerDriver built with entropy=True")
        loss = loss - config.entropy_coef * torch.stack(driver.entropies).sum()
    if not torch.isfinite(loss):
        return UpdateLosses(loss, policy_loss, value_loss)
    for p in params:  # opt.zero_grad(set_to_none=True), without its profiler hooks
        p.grad = None
    loss.backward()
    torch.nn.utils.clip_grad_norm_(params, config.max_grad_norm)
    opt.step()
    return UpdateLosses(loss, policy_loss, value_loss)


class ChoreographerLanes(HeadsLanes):
    """Greedy evaluation of one choreographer on many episodes in lockstep (``run_lockstep``): each lane
    is a :class:`ChoreographerDriver` (its generators, LSTM state, yaw rule and rewards), and one batched
    FE + readout + LSTM forward answers every lane at a decision point. No learning."""

    lanes: Sequence[ChoreographerDriver]  # what its lane_driver builds

    def __init__(self, template: ChoreographerDriver, lanes: int):
        def lane_driver(policy: FrozenPolicy) -> ChoreographerDriver:
            return ChoreographerDriver(policy, template.readout, template.model, "greedy", learn=False,
                                       decides_after_timeout=template.decides_after_timeout,
                                       phase_commands="reference" if template.reference_commands else "ours")

        super().__init__(template.policy, lanes, lane_driver)
        self.readout, self.model = template.readout, template.model

    def decide(self, lanes: list[int], requests: list[Decision]) -> None:
        drivers = [self.lanes[lane] for lane in lanes]
        x = torch.from_numpy(np.stack([r.net_input for r in requests]))
        with torch.no_grad():
            fc1, fc2 = self.policy.batch_feature_layers(x)
            readout = self.readout(fc1, fc2, [d.choice_gen for d in drivers])
            state = (torch.cat([d.state[0] for d in drivers]), torch.cat([d.state[1] for d in drivers]))
            _, logits, (h, c) = self.model.forward_batch(readout, state)
            choices = logits.argmax(dim=1).tolist()
        for k, (driver, request) in enumerate(zip(drivers, requests)):
            driver.state = (h[k : k + 1], c[k : k + 1])
            driver.take(request.phase, choices[k])


def evaluate(driver: ChoreographerDriver, runners: list[EpisodeRunner], episodes: int) -> float:
    """Greedy evaluation on the fixed evaluation seeds, in lockstep on ``runners``; no learning."""
    lanes = ChoreographerLanes(driver, len(runners))
    seeds = [EpisodeSeed.derive(EVAL_SEED, i, EVAL_STREAM) for i in range(episodes)]
    return sum(r.success for r in run_lockstep(runners, lanes, seeds)) / episodes


def train_choreographer(
    config: ChoreographerConfig,
    out_dir: str | Path,
    behaviours: ReactiveNet,
    encoder: VAE | None = None,
    progress: bool = True,
    provenance: Provenance | None = None,
    env_factory: Callable[[], FetchPickAndPlaceRotEnv] | None = None,
    tensorboard: bool = True,
) -> RunResult:
    """Train (or resume, or return the finished result of) one run into ``out_dir`` (a
    :class:`~introspect.rundir.RunDir`: refused if it holds another run, locked while it runs).

    ``env_factory``: makes the environments (training's and the evaluation lanes'; default: the config's).
    ``tensorboard``: also write event files to ``out_dir/tb`` if TensorBoard is installed.
    """
    config.validate()
    if config.uses_vae() and encoder is None:
        raise UsageError(f"variant {config.variant} needs a trained VAE: pass its encoder")
    run = RunDir(out_dir, "choreographer run", config_cls=ChoreographerConfig)
    identity = run_identity(config, provenance)
    factory = env_factory or functools.partial(make_env, EnvOptions.of(config))
    result = run.run(identity, lambda: _train(config, run, identity, behaviours, encoder, progress, factory,
                                              tensorboard))
    return read_run_result(run.path) if result is None else result


def _restore(ck: dict[str, Any], run: RunDir, model: ActorCritic, readout: Readout,
             opt: torch.optim.Optimizer) -> tuple[int, list[list[Any]], list[list[Any]]]:
    """Load a checkpoint (already checked for its keys) into the learner; UsageError naming what is wrong."""
    try:
        model.load_state_dict(ck["model"])
        readout.load_state_dict(ck["readout"])
        opt.load_state_dict(ck["optimizer"])
        for group in opt.param_groups:  # checkpoints from before foreach was set carry foreach=None
            group["foreach"] = True
        torch.set_rng_state(ck["torch_rng"])
        start = int(ck["episode"])
        train_rows, eval_rows = [list(r) for r in ck["train"]], [list(r) for r in ck["eval"]]
    except CHECKPOINT_ERRORS as exc:
        raise checkpoint_mismatch(run.checkpoint, exc) from None
    if not 0 <= start or len(train_rows) != start:
        raise UsageError(f"checkpoint {run.checkpoint} is inconsistent (episode {start}, {len(train_rows)} "
                         "training rows); remove it to start the run over")
    return start, train_rows, eval_rows


def _train(config: ChoreographerConfig, run: RunDir, identity: dict[str, Any], behaviours: ReactiveNet,
           encoder: VAE | None, progress: bool,
           env_factory: Callable[[], FetchPickAndPlaceRotEnv],
           tensorboard: bool) -> RunResult:
    """The training loop, in a locked run folder that is new or holds this run unfinished."""
    out = run.path
    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    readout, model, params, opt = make_learner(config, encoder)
    start = 0
    train_rows: list[list[Any]] = []  # the CSVs' rows (Any: counts, formatted numbers, the choices)
    eval_rows: list[list[Any]] = []
    ck = run.load_checkpoint(CKPT_KEYS)
    if ck is not None:
        run.clear_failure()
        start, train_rows, eval_rows = _restore(ck, run, model, readout, opt)
    else:
        run.start(identity, machine_info())

    policy = FrozenPolicy(behaviours)
    evaluation_points = set(config.evaluation_points())
    runner = EpisodeRunner(env_factory(), config.noise, policy.approach_input_offset)
    # the evaluation's lockstep lanes, each on its own environment
    eval_runners = [EpisodeRunner(env_factory(), config.noise, policy.approach_input_offset)
                    for _ in range(min(LOCKSTEP_LANES, config.eval_episodes))]
    driver = ChoreographerDriver(policy, readout, model, config.action_selection, learn=True,
                                 entropy=config.entropy_coef > 0,
                                 decides_after_timeout=config.timeout_decisions == "reference",
                                 phase_commands=config.phase_commands)

    def write_csvs() -> None:
        atomic_write_csv(out / TRAIN_CSV, TRAIN_HEADER, train_rows)
        atomic_write_csv(out / EVAL_CSV, EVAL_HEADER, eval_rows)

    def fail(note: str, message: str) -> NumericalFault:  # the diagnostic in FAILED, the fault's line
        tb.close()
        return NumericalFault(f"{message} in {out}; diagnostic in {run.fail(note)}")

    # TensorBoard curves when the extra is installed (CSVs stay the source of truth); a resumed run
    # purges the replayed steps.
    tb = TensorBoardLog(out / TB_DIR, enabled=tensorboard, purge_step=start + 1 if start else None)
    if progress and start == 0:
        sys.stderr.write(tb.hint() + "\n")
    bar = ProgressBar(config, start, progress)
    if eval_rows:
        bar.evaluated(float(eval_rows[-1][1]))
    for episode in range(start, config.episodes):
        result = runner.run(driver, EpisodeSeed.derive(config.seed, episode, CHOREOGRAPHER_TRAIN_STREAM))
        losses = a2c_update(config, driver, params, opt)
        if not torch.isfinite(losses.total):
            raise fail(f"non-finite loss {losses.total.item()} at training episode {episode}",
                       f"non-finite loss at episode {episode}")
        values = [v.item() for v in driver.values] + [None] * (len(BEHAVIOURS) - len(driver.values))
        train_rows.append(
            [episode + 1, _fmt(sum(driver.rewards)), int(result.success)]
            + ["" if v is None else _fmt(v) for v in values]
            + ["-".join(map(str, driver.choices))]
        )
        done = episode + 1
        if tb.available:
            tb.scalars({"train/success": float(result.success), "train/reward": sum(driver.rewards),
                        "value/approach": values[0], "value/grasp": values[1], "value/retract": values[2],
                        "loss/policy": losses.policy.item(), "loss/value": losses.value.item()}, done)
        if done in evaluation_points:
            success = evaluate(driver, eval_runners, config.eval_episodes)
            eval_rows.append([done, _fmt(success)])
            bar.evaluated(success)
            tb.scalar("eval/success", success, done)
            if not all(torch.isfinite(p).all() for p in params):
                raise fail(f"non-finite weights after training episode {done}",
                           f"non-finite weights after episode {done}")
            write_csvs()
            tb.flush()  # the curves are at least as far as the checkpoint
            run.save_checkpoint(
                {"model": model.state_dict(), "readout": readout.state_dict(), "optimizer": opt.state_dict(),
                 "torch_rng": torch.get_rng_state(), "episode": done, "train": train_rows, "eval": eval_rows})
        bar.episode(values)
    bar.close()
    tb.close()
    write_csvs()
    atomic_torch_save(out / MODEL_FILE, {"model": model.state_dict(), "readout": readout.state_dict()})
    run_result = RunResult(variant=config.variant, seed=config.seed, noise=config.noise, episodes=config.episodes,
                           final_success=float(eval_rows[-1][1]), out=str(out))
    run.finish(run_result.to_json())
    return run_result


class ProgressBar:
    """The run's tqdm bar: episodes, the last evaluation and the mean values of the last 50 episodes."""

    def __init__(self, config: ChoreographerConfig, start: int, enabled: bool):
        self.enabled = enabled
        self.bar = tqdm(total=config.episodes, initial=start, desc=f"{config.variant} s{config.seed}",
                        disable=not enabled, dynamic_ncols=True)
        self.last_eval = float("nan")
        self.recent: list[list[float | None]] = []

    def evaluated(self, success: float) -> None:
        self.last_eval = success

    def episode(self, values: list[float | None]) -> None:
        self.bar.update(1)
        if not self.enabled:
            return
        self.recent = (self.recent + [values])[-50:]
        if self.bar.n % 10 == 0:
            means = [np.mean([v[i] for v in self.recent if v[i] is not None] or [np.nan])
                     for i in range(len(BEHAVIOURS))]
            self.bar.set_postfix(eval=f"{self.last_eval:.2f}", V=" ".join(f"{m:+.2f}" for m in means))

    def close(self) -> None:
        self.bar.close()

"""Training the choreographer (SPEC §5), top to bottom.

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

import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.choreographer import VAE_VARIANTS, VARIANTS
from introspect.choreographer.actor_critic import INITS, ActorCritic, a2c_losses
from introspect.choreographer.readouts import Readout, make_readout
from introspect.env.fetch_rot import FetchPickAndPlaceRotEnv
from introspect.env.runner import RETRACT, EpisodeResult, EpisodeRunner, EpisodeSeed, make_env, run_episodes
from introspect.errors import NumericalFault, UsageError
from introspect.fileio import (
    LOCK_NAME,
    atomic_torch_save,
    atomic_write_csv,
    atomic_write_json,
    check_writable_dir,
    DirectoryLock,
    load_checkpoint,
    read_json,
)
from introspect.machine import machine_info
from introspect.tblog import TensorBoardLog

EVAL_SEED = 2021  # evaluation episodes are the same for every run, seed and variant
TRAIN_STREAM, EVAL_STREAM = 0, 1
TIMEOUT_DECISIONS = ("reference", "stop")
MACHINE_KEY = "machine"  # config.json's record of where the run was made (not compared on resume)
MAX_SEED = 2**32 - 1
CKPT_KEYS = ("model", "readout", "optimizer", "torch_rng", "episode", "train", "eval")
RUN_FILES = frozenset({"FAILED", LOCK_NAME})  # what an empty run folder may hold: an earlier failure, the lock


@dataclass
class ChoreographerConfig:
    variant: str = "bbrl"  # readout: bbrl | means_fe | means | means_logvar | sample
    episodes: int = 2000  # training episodes
    eval_every: int = 100  # training episodes between evaluations
    eval_episodes: int = 100  # greedy evaluation episodes on fixed seeds
    seed: int = 0  # run seed: init, training episodes, sampling
    noise: float = 0.0  # observation noise level on the network input
    gamma: float = 0.9  # discount
    tau: float = 1.0  # GAE lambda
    value_coef: float = 0.5  # weight of the value loss
    entropy_coef: float = 0.0  # reference: no entropy term
    max_grad_norm: float = 250.0  # grad-norm clip
    lr: float = 1e-4  # Adam learning rate (actor-critic and, if any, the encoder)
    action_selection: str = "greedy"  # greedy (reference) | sample
    init: str = "reference"  # reference: Xavier on actor/critic weights only | xavier_all (LSTM too, zero biases)
    timeout_decisions: str = "reference"  # reference: decisions go on after a time-out | stop: they end there

    def validate(self) -> None:
        if self.variant not in VARIANTS:
            raise UsageError(f"unknown variant {self.variant!r}; choose from {', '.join(VARIANTS)}")
        for name in ("episodes", "eval_every", "eval_episodes"):
            if int(getattr(self, name)) <= 0:
                raise UsageError(f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        if self.eval_every > self.episodes:
            raise UsageError(f"--eval-every ({self.eval_every}) is larger than --episodes ({self.episodes})")
        if not 0.0 <= self.noise <= 1.0:
            raise UsageError(f"noise level must be in [0, 1], got {self.noise}")
        if self.action_selection not in ("greedy", "sample"):
            raise UsageError(f"--action-selection must be greedy or sample, got {self.action_selection!r}")
        if not 0 <= self.seed <= MAX_SEED:
            raise UsageError(f"seed must be in [0, {MAX_SEED}], got {self.seed}")
        if self.init not in INITS:
            raise UsageError(f"--init must be one of {', '.join(INITS)}, got {self.init!r}")
        if self.timeout_decisions not in TIMEOUT_DECISIONS:
            raise UsageError(f"--timeout-decisions must be one of {', '.join(TIMEOUT_DECISIONS)}, "
                             f"got {self.timeout_decisions!r}")
        if not (math.isfinite(self.entropy_coef) and self.entropy_coef >= 0):
            raise UsageError(f"--entropy-coef must be a finite non-negative number, got {self.entropy_coef}")


class ChoreographerDriver(HeadsDriver):
    """At each decision point the actor-critic picks the head that drives the phase."""

    def __init__(self, policy: FrozenPolicy, readout: Readout, model: ActorCritic, selection: str, learn: bool,
                 entropy: bool = False, decides_after_timeout: bool = True):
        super().__init__(policy)
        self.decides_after_timeout = decides_after_timeout  # the runner then visits the phases left unrun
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
        self.behaviour = choice
        self.choices.append(choice)
        self.values.append(value)
        self.log_probs.append(log_p[choice])
        if self.keep_entropy:
            self.entropies.append(-(log_p.exp() * log_p).sum())

    def end_phase(self, phase: int, completed: bool) -> None:
        if phase < RETRACT:  # approach and grasp: did the phase finish before the step limit?
            self.rewards.append(1.0 if completed else -1.0)

    def end_episode(self, result: EpisodeResult) -> None:
        if len(self.choices) == 3:  # the retract decision was made (always, by the reference rule): the outcome
            self.rewards.append(1.0 if result.success else -1.0)


TRAIN_HEADER = ["episode", "reward", "success", "value_approach", "value_grasp", "value_retract", "behaviours"]
EVAL_HEADER = ["episode", "success"]


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def make_learner(
    config: ChoreographerConfig, encoder: torch.nn.Module | None
) -> tuple[Readout, ActorCritic, list[torch.nn.Parameter], torch.optim.Optimizer]:
    """Readout, actor-critic, their parameters and the Adam optimizer over all of them."""
    readout = make_readout(config.variant, encoder)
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


def evaluate(driver: ChoreographerDriver, runner: EpisodeRunner, episodes: int) -> float:
    """Greedy evaluation on the fixed evaluation seeds; no learning."""
    sel, learn = driver.selection, driver.learn
    driver.selection, driver.learn = "greedy", False
    try:
        results = run_episodes(runner, driver, episodes, EVAL_SEED, EVAL_STREAM)
    finally:
        driver.selection, driver.learn = sel, learn
    return sum(r.success for r in results) / episodes


def train_choreographer(
    config: ChoreographerConfig,
    out_dir: str | Path,
    behaviours: ReactiveNet,
    encoder: torch.nn.Module | None = None,
    progress: bool = True,
    provenance: dict | None = None,
    env: FetchPickAndPlaceRotEnv | None = None,
    tensorboard: bool = True,
) -> dict:
    """Train (or resume, or return the finished result of) one run into ``out_dir``.

    ``env``: the environment to run (default: a new one; the bench passes one whose physics it times).
    ``tensorboard``: also write event files to ``out_dir/tb`` if TensorBoard is installed.
    ``out_dir/.lock`` keeps a second process off the run (InUseError).
    """
    config.validate()
    if config.variant in VAE_VARIANTS and encoder is None:
        raise UsageError(f"variant {config.variant} needs a trained VAE: pass --vae FILE")
    out = Path(out_dir)
    identity = {**asdict(config), **(provenance or {})}
    done = _run_state(out, identity)  # refused here, before the lock creates anything
    if done is not None:
        return done
    check_writable_dir(out, "run folder")
    with DirectoryLock(out):  # one process per run folder; the state is read again under the lock
        done = _run_state(out, identity)
        if done is not None:
            return done
        return _train_locked(config, out, identity, behaviours, encoder, progress, env, tensorboard)


def _run_state(out: Path, identity: dict) -> dict | None:
    """The result of the finished run in ``out``, or None if it is to be (re)started or resumed;
    UsageError if ``out`` holds anything else."""
    cfg_path, done_path = out / "config.json", out / "result.json"
    if cfg_path.exists():
        old = read_json(cfg_path, "run config")
        if not isinstance(old, dict):
            raise UsageError(f"{cfg_path} holds a JSON {type(old).__name__}, not a run config; choose another --out")
        old = {k: v for k, v in old.items() if k != MACHINE_KEY}  # where it was made: a record, not identity
        if old != identity:
            diff = sorted(k for k in set(old) | set(identity) if old.get(k) != identity.get(k))
            raise UsageError(f"{out} holds a different run (differs in {', '.join(diff)}); choose another --out")
        if done_path.exists():
            result = read_json(done_path, "run result")
            if not isinstance(result, dict):
                raise UsageError(f"{done_path} holds a JSON {type(result).__name__}, not a run result")
            return result
    elif out.exists() or out.is_symlink():
        if not out.is_dir():
            raise UsageError(f"{out} is not a folder; choose another --out")
        try:
            names = [p.name for p in out.iterdir()]
        except OSError as exc:
            from introspect.fileio import os_fault

            raise os_fault(exc, "read the run folder", out) from None
        if any(n not in RUN_FILES for n in names):
            raise UsageError(f"{out} is not an empty folder and holds no choreographer run")
    return None


def _restore(ck: dict, ckpt_path: Path, model: ActorCritic, readout: Readout, opt: torch.optim.Optimizer) -> tuple:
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
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as exc:
        msg = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"checkpoint {ckpt_path} does not fit this run ({msg}); remove it to start over") from None
    if not 0 <= start or len(train_rows) != start:
        raise UsageError(f"checkpoint {ckpt_path} is inconsistent (episode {start}, {len(train_rows)} training "
                         "rows); remove it to start the run over")
    return start, train_rows, eval_rows


def _train_locked(config: ChoreographerConfig, out: Path, identity: dict, behaviours: ReactiveNet,
                  encoder: torch.nn.Module | None, progress: bool, env: FetchPickAndPlaceRotEnv | None,
                  tensorboard: bool) -> dict:
    from tqdm import tqdm

    cfg_path, ckpt_path, done_path = out / "config.json", out / "checkpoint.pt", out / "result.json"
    if (out / "FAILED").exists():  # an earlier attempt failed (or was interrupted): this one starts clean
        (out / "FAILED").unlink()

    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    readout, model, params, opt = make_learner(config, encoder)
    start, train_rows, eval_rows = 0, [], []
    if ckpt_path.exists():
        start, train_rows, eval_rows = _restore(load_checkpoint(ckpt_path, CKPT_KEYS), ckpt_path, model,
                                                readout, opt)
    else:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(cfg_path, {**identity, MACHINE_KEY: machine_info()})

    policy = FrozenPolicy(behaviours)
    runner = EpisodeRunner(env if env is not None else make_env(), config.noise)
    driver = ChoreographerDriver(policy, readout, model, config.action_selection, learn=True,
                                 entropy=config.entropy_coef > 0,
                                 decides_after_timeout=config.timeout_decisions == "reference")

    def write_csvs() -> None:
        atomic_write_csv(out / "train.csv", TRAIN_HEADER, train_rows)
        atomic_write_csv(out / "eval.csv", EVAL_HEADER, eval_rows)

    # TensorBoard curves when the extra is installed (CSVs stay the source of truth); a resumed run
    # purges the replayed steps.
    tb = TensorBoardLog(out / "tb", enabled=tensorboard, purge_step=start + 1 if start else None)
    if progress and start == 0:
        sys.stderr.write(tb.hint() + "\n")
    bar = tqdm(total=config.episodes, initial=start, desc=f"{config.variant} s{config.seed}", disable=not progress,
               dynamic_ncols=True)
    last_eval = float(eval_rows[-1][1]) if eval_rows else float("nan")
    for episode in range(start, config.episodes):
        result = runner.run(driver, EpisodeSeed.derive(config.seed, episode, TRAIN_STREAM))
        losses = a2c_update(config, driver, params, opt)
        loss = losses.total
        if not torch.isfinite(loss):
            tb.close()
            atomic_write_text_failed(out, f"non-finite loss {loss.item()} at training episode {episode}")
            raise NumericalFault(f"non-finite loss at episode {episode} in {out}; diagnostic in {out / 'FAILED'}")
        values = [v.item() for v in driver.values] + [None] * (3 - len(driver.values))
        train_rows.append(
            [episode + 1, _fmt(sum(driver.rewards)), int(result.success)]
            + ["" if v is None else _fmt(v) for v in values]
            + ["-".join(map(str, driver.choices))]
        )
        bar.update(1)
        done = episode + 1
        if tb.available:
            tb.scalars({"train/success": float(result.success), "train/reward": sum(driver.rewards),
                        "value/approach": values[0], "value/grasp": values[1], "value/retract": values[2],
                        "loss/policy": losses.policy.item(), "loss/value": losses.value.item()}, done)
        if done % config.eval_every == 0 or done == config.episodes:
            last_eval = evaluate(driver, runner, config.eval_episodes)
            eval_rows.append([done, _fmt(last_eval)])
            tb.scalar("eval/success", last_eval, done)
            if not all(torch.isfinite(p).all() for p in params):
                atomic_write_text_failed(out, f"non-finite weights after training episode {done}")
                raise NumericalFault(f"non-finite weights after episode {done} in {out}; diagnostic in {out / 'FAILED'}")
            write_csvs()
            tb.flush()  # the curves are at least as far as the checkpoint
            atomic_torch_save(
                ckpt_path,
                {"model": model.state_dict(), "readout": readout.state_dict(), "optimizer": opt.state_dict(),
                 "torch_rng": torch.get_rng_state(), "episode": done, "train": train_rows, "eval": eval_rows},
            )
        if progress and done % 10 == 0:
            v = [r[3:6] for r in train_rows[-50:]]
            mean_v = [np.mean([float(x[i]) for x in v if x[i] != ""] or [np.nan]) for i in range(3)]
            bar.set_postfix(eval=f"{last_eval:.2f}", V=" ".join(f"{m:+.2f}" for m in mean_v))
    bar.close()
    tb.close()
    write_csvs()
    atomic_torch_save(out / "model.pt", {"model": model.state_dict(), "readout": readout.state_dict()})
    final = float(eval_rows[-1][1])
    result = {"variant": config.variant, "seed": config.seed, "noise": config.noise, "episodes": config.episodes,
              "final_success": final, "out": str(out)}
    atomic_write_json(done_path, result)
    ckpt_path.unlink(missing_ok=True)
    return result


def atomic_write_text_failed(out: Path, message: str) -> None:
    from introspect.fileio import atomic_write_text

    atomic_write_text(out / "FAILED", message + "\n")

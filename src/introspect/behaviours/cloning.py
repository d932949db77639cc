"""Staged online behaviour cloning (protocol §4), top to bottom.

Stage k trains the head of behaviour k: in its own phase the learner's action
drives the robot and takes one Adam step per env step on MSE(action, expert
command); the expert drives every other phase. Stage 1 (approach) trains the
feature extractor too; stages 2 and 3 leave it frozen.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from introspect.behaviours.config import CloningConfig
from introspect.behaviours.io import BEHAVIOURS_FILE, load_behaviours, save_behaviours
from introspect.behaviours.networks import ReactiveNet
from introspect.env import BEHAVIOURS
from introspect.env.expert import XYZ_GAIN, expert_command
from introspect.env.options import EnvOptions
from introspect.env.runner import (
    APPROACH,
    REFERENCE_GRIPPER,
    RETRACT,
    DriverBase,
    EpisodeRunner,
    make_env,
    phase_target,
)
from introspect.env.seeds import CLONING_STREAMS, EpisodeSeed
from introspect.errors import NumericalFault
from introspect.fileio import atomic_write_csv
from introspect.machine import machine_info
from introspect.rundir import CHECKPOINT_ERRORS, RunDir, checkpoint_mismatch


class CloningDriver(DriverBase):
    """The learner drives (and learns) in its own phase; the expert drives the others.

    ``unclipped``: the xyz target is 6*t itself, not the expert's command clipped to [-1, 1] (the
    reference: a tanh action chases targets it cannot reach). ``per_dimension``: in the retract stage one
    Adam step per action dimension's squared error, as the reference's loop; its ``zero_grad`` (torch 1.3)
    zeroed the gradients rather than dropping them, so every step also moves the other dimensions' layers
    by their Adam momentum, and so does ours. Otherwise one step on the summed error. ``reference_gripper``:
    the grasp phase closes at the reference's -0.01 in the grasp and retract stages (its approach stage's
    -0.02 is the expert's)."""

    def __init__(self, net: ReactiveNet, stage: int, optimizer: torch.optim.Optimizer,
                 unclipped: bool = False, per_dimension: bool = False, reference_gripper: bool = False):
        self.net, self.stage, self.opt = net, stage, optimizer
        if reference_gripper and stage != APPROACH:
            self.gripper = REFERENCE_GRIPPER
        self.unclipped = unclipped
        self.per_dimension = per_dimension and stage == RETRACT
        self.params = [p for group in optimizer.param_groups for p in group["params"]]
        self.dims = len(net.head(stage).dims)
        self.turns = "yaw" in net.head(stage).dims  # only the grasp head commands the wrist's yaw
        self.gen = torch.Generator()
        self.losses: list[float] = []
        self._out = np.empty(4, dtype=np.float32)

    def start_episode(self, seed: EpisodeSeed) -> None:
        self.gen.manual_seed(seed.policy)
        self.losses = []

    def command(self, phase: int, net_input: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        expert = expert_command(phase, obs, goal, self._out)
        if phase != self.stage:
            return expert
        x = torch.from_numpy(net_input)
        if self.stage == 0:
            feats = self.net.features(x)
        else:  # FE frozen: no graph through it
            with torch.no_grad():
                feats = self.net.features(x)
        eps = torch.randn(self.dims, generator=self.gen)
        action = self.net.act(self.stage, feats, eps)
        target_np = expert[: self.dims].copy()
        if self.unclipped:  # xyz only; the grasp head's yaw target stays the expert's
            target_np[:3] = XYZ_GAIN * phase_target(phase, obs, goal)
        target = torch.from_numpy(target_np)
        errors = (action - target) ** 2
        if self.per_dimension:  # each dimension's own step; the action was computed once, before them
            for d in range(self.dims):
                self._step(errors[d], retain_graph=d < self.dims - 1, keep_zero_grads=True)
        else:
            self._step(errors.sum())
        self.losses.append(float(errors.detach().sum()))
        out = expert.copy()
        out[: self.dims] = action.detach().numpy()
        if not self.turns:
            out[3] = 0.0  # approach/retract heads have no yaw output
        return out

    def _step(self, loss: torch.Tensor, retain_graph: bool = False, keep_zero_grads: bool = False) -> None:
        for param in self.params:  # opt.zero_grad(set_to_none=not keep_zero_grads), without its profiler hooks
            if keep_zero_grads and param.grad is not None:
                param.grad.zero_()
            else:
                param.grad = None
        loss.backward(retain_graph=retain_graph)
        self.opt.step()


def _stage_optimizer(net: ReactiveNet, stage: int, lr: float) -> torch.optim.Optimizer:
    params = list(net.head(stage).parameters())
    if stage == 0:
        params = net.feature_parameters() + params
    # foreach: the per-tensor loop's arithmetic in fewer calls (bit-identical), per env step here
    return torch.optim.Adam(params, lr=lr, foreach=True)


LOG_CSV = "log.csv"  # one row per cloning episode
LOG_HEADER = ["stage", "episode", "loss", "success"]


def train_behaviours(config: CloningConfig, out_dir: str | Path, progress: bool = True) -> dict[str, str]:
    """Run (or resume) staged cloning into ``out_dir``; returns a summary dict.

    ``out_dir`` is a :class:`~introspect.rundir.RunDir` whose done marker is ``behaviours.pt``
    (plain state dict); beside it ``config.json``, ``log.csv`` and, while running, ``checkpoint.pt``
    (model, optimizer, stage, episode, log).
    """
    config.validate()
    run = RunDir(out_dir, "behaviour-cloning run", done_file=BEHAVIOURS_FILE, config_cls=CloningConfig)
    if run.is_complete(config.identity()):  # refused or complete, before the lock creates anything
        return {"status": "complete", "out": str(run.path)}
    if config.init:  # the behaviours it starts from are read before the long work, and never written over
        load_behaviours(config.init)
    result = run.run(config.identity(), lambda: _train_behaviours_locked(config, run, progress))
    return {"status": "complete", "out": str(run.path)} if result is None else result


CKPT_KEYS = ("model", "optimizer", "stage", "episode", "log")


def _train_behaviours_locked(config: CloningConfig, run: RunDir, progress: bool) -> dict[str, str]:
    out = run.path
    torch.manual_seed(config.seed)
    net = ReactiveNet(config.fe_init, config.approach_input, EnvOptions.of(config))
    if config.init:
        net.load_state_dict(load_behaviours(config.init).state_dict())
        net.set_env(EnvOptions.of(config))  # cloning goes on in this run's environment
        net.train()
    stage, episode, log_rows = 0, 0, []
    while stage < len(BEHAVIOURS) and config.episodes[stage] == 0:
        stage += 1
    opt = _stage_optimizer(net, stage, config.lr)
    ck = run.load_checkpoint(CKPT_KEYS)
    if ck is not None:
        run.clear_failure()
        try:
            net.load_state_dict(ck["model"])
            stage, episode = int(ck["stage"]), int(ck["episode"])
            if not (0 <= stage <= len(BEHAVIOURS) and episode >= 0):
                raise ValueError(f"stage {stage}, episode {episode}")
            log_rows = [list(r) for r in ck["log"]]
            opt = _stage_optimizer(net, min(stage, len(BEHAVIOURS) - 1), config.lr)
            opt.load_state_dict(ck["optimizer"])
        except CHECKPOINT_ERRORS as exc:
            raise checkpoint_mismatch(run.checkpoint, exc) from None
        for group in opt.param_groups:  # checkpoints from before foreach was set carry foreach=None
            group["foreach"] = True
    else:
        run.start(config.identity(), machine_info())

    # the FE's approach input is the network's (from --init, when continuing from trained behaviours)
    runner = EpisodeRunner(make_env(net.env_options()), config.noise, float(net.approach_input_offset))
    torch.set_num_threads(1)

    def checkpoint(next_stage: int, next_episode: int) -> None:
        run.save_checkpoint({"model": net.state_dict(), "optimizer": opt.state_dict(), "stage": next_stage,
                             "episode": next_episode, "log": log_rows})
        atomic_write_csv(out / LOG_CSV, LOG_HEADER, log_rows)

    while stage < len(BEHAVIOURS):
        driver = CloningDriver(net, stage, opt, unclipped=config.targets == "unclipped",
                               per_dimension=config.retract_steps == "per_dimension",
                               reference_gripper=config.grasp_gripper == "reference")
        n = config.episodes[stage]
        bar = tqdm(total=n, initial=episode, desc=f"clone {BEHAVIOURS[stage]}", disable=not progress,
                   dynamic_ncols=True)
        recent: list[tuple[float, bool]] = []
        while episode < n:
            res = runner.run(driver, EpisodeSeed.derive(config.seed, episode, CLONING_STREAMS[stage]))
            loss = float(np.mean(driver.losses)) if driver.losses else float("nan")
            if not np.isfinite(loss) and driver.losses:
                msg = f"non-finite cloning loss {loss} in stage {BEHAVIOURS[stage]}, episode {episode}"
                raise NumericalFault(f"{msg}; diagnostic in {run.fail(msg)}")
            log_rows.append([BEHAVIOURS[stage], episode, f"{loss:.6g}", int(res.success)])
            recent = (recent + [(loss, res.success)])[-100:]
            episode += 1
            bar.update(1)
            if progress and episode % 20 == 0:
                ls = [r[0] for r in recent if np.isfinite(r[0])]
                bar.set_postfix(loss=f"{np.mean(ls) if ls else float('nan'):.4f}",
                                success=f"{np.mean([r[1] for r in recent]):.2f}")
            if episode % config.checkpoint_every == 0 and episode < n:
                checkpoint(stage, episode)
        bar.close()
        stage, episode = stage + 1, 0
        while stage < len(BEHAVIOURS) and config.episodes[stage] == 0:
            stage += 1
        if stage < len(BEHAVIOURS):
            opt = _stage_optimizer(net, stage, config.lr)
        checkpoint(stage, episode)

    atomic_write_csv(out / LOG_CSV, LOG_HEADER, log_rows)
    save_behaviours(net, out, meta={**config.identity()})  # the done marker, last
    run.finish()
    return {"status": "trained", "out": str(out)}

"""``introspect bench``: training throughput as a ratio to raw MuJoCo stepping.

In this process: (a) physics, only ``mj_step`` (20 sub-steps) timed, under an
expert workload; (b) the bare env step; (c) behaviour cloning and recording activations; (d) choreographer
training and its greedy evaluation (lockstep) per variant of the paper. Then (e) two training runs in two
worker processes against one run in the same workers, (f) a whole ``train-choreographer``
process, start-up included, against the physics time of the same work, and (g)
a whole ``reproduce`` sweep of a small preset (smoke by default) on 2 workers:
its efficiency (busy core-seconds / (workers x wall)) and physics ratio (MuJoCo
seconds / (workers x wall)). (a)-(f) are env steps per second, their ratio to (a),
and for (c), (d) and (f) the ratio to the physics time of the same episodes
(``ratio_to_own_physics``: a learner's episodes make other contacts than the
expert's, so their physics costs differ). Every physics time is :class:`~.cost.PhysicsMeter`'s.

The result is a :class:`~.bench_result.BenchResult` (its JSON is the ``--json`` document).
:func:`measure_rates` is ``reproduce --plan``'s calibration: the same measurements, of the kinds of work a
sweep does.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch

from introspect.behaviours.cloning import CloningDriver, _stage_optimizer
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.choreographer import PAPER_VARIANTS, VAE_VARIANTS
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.records import Provenance
from introspect.choreographer.train import ChoreographerDriver, a2c_update, evaluate, make_learner, train_choreographer
from introspect.env.config import LOCKSTEP_LANES
from introspect.env.expert import ExpertDriver
from introspect.env.runner import EPISODE_STEPS, EpisodeRunner, make_env
from introspect.env.seeds import BENCH_STREAM, BENCH_TRAINING_STREAM, EpisodeSeed
from introspect.errors import UsageError
from introspect.experiments.analysis.build import REPORTING
from introspect.experiments.bench.projection import ENCODER_VARIANT, FE_VARIANT, Rates, at_task_physics, project
from introspect.experiments.bench.result import (
    BenchResult,
    Measure,
    Projections,
    SweepFailure,
    SweepMeasure,
    TwoProcesses,
    WholeProcess,
)
from introspect.experiments.config import BenchConfig
from introspect.experiments.presets import PRESETS
from introspect.experiments.sweep.cost import PhysicsMeter
from introspect.experiments.sweep.engine import SweepConfig, reproduce
from introspect.introspection.jobs import RecordingConfig, collect_activations
from introspect.introspection.vae import VAE
from introspect.rundir import EVAL_CSV, TRAIN_CSV


# ----------------------------------------------------------------------------- the measurements
def _measure(episodes: int, play: Callable[[], object]) -> tuple[float, float]:
    """Times ``play()``, which plays ``episodes`` episodes on environments made beforehand (making them is
    not timed): env steps per second of its wall time, and per second of its own physics (``mj_step``)."""
    steps = episodes * EPISODE_STEPS
    with PhysicsMeter() as meter:
        t = time.perf_counter()
        play()
        wall = time.perf_counter() - t
    return steps / wall, steps / meter.seconds


def _episodes(runner: EpisodeRunner, driver: Any, episodes: int, stream: int,
              after_each: Callable[[], object] | None = None) -> Callable[[], None]:
    """Plays ``episodes`` episodes of ``driver`` on the bench's seeds of ``stream`` (``after_each``: an update)."""
    def play() -> None:
        for i in range(episodes):
            runner.run(driver, EpisodeSeed.derive(0, i, stream))
            if after_each is not None:
                after_each()
    return play


def _physics_and_env(episodes: int) -> tuple[float, float]:
    """Steps/s of mj_step alone and of the env step the runner uses, on the same expert episodes."""
    env = make_env()
    runner = EpisodeRunner(env, 0.0)
    step_time = [0.0]
    inner_step = env.fast_step

    def timed_step(action: np.ndarray) -> np.ndarray:  # the bare env step: what the runner calls, physics included
        t = time.perf_counter()
        out = inner_step(action)
        step_time[0] += time.perf_counter() - t
        return out

    env.fast_step = timed_step  # type: ignore[method-assign]  # the bench times the env's own step
    _, physics = _measure(episodes, _episodes(runner, ExpertDriver(), episodes, BENCH_STREAM))
    return physics, episodes * EPISODE_STEPS / step_time[0]


def _cloning(episodes: int) -> tuple[float, float]:
    torch.manual_seed(0)
    net = ReactiveNet()
    runner = EpisodeRunner(make_env(), 0.0)
    driver = CloningDriver(net, 2, _stage_optimizer(net, 2, 1e-4))
    return _measure(episodes, _episodes(runner, driver, episodes, BENCH_TRAINING_STREAM))


def _recording(episodes: int) -> tuple[float, float]:
    """Env steps/s of recording activations (``collect_activations``, the shipped behaviours driving)."""

    with tempfile.TemporaryDirectory() as tmp:
        return _measure(episodes, lambda: collect_activations(None, f"{tmp}/activations.npz",
                                                              RecordingConfig(episodes=episodes)))


def _choreographer_learner(
    variant: str,
) -> tuple[ChoreographerConfig, list[torch.nn.Parameter], torch.optim.Optimizer, ChoreographerDriver]:
    """A fresh learner of ``variant`` (a fresh VAE for the variants that read one) on the shipped behaviours."""

    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = ChoreographerConfig(variant=variant)
    readout, model, params, opt = make_learner(config, VAE() if variant in VAE_VARIANTS else None)
    policy = FrozenPolicy(load_behaviours())
    return config, params, opt, ChoreographerDriver(policy, readout, model, "greedy", learn=True)


def _choreographer(variant: str, episodes: int) -> tuple[float, float]:
    """Env steps/s of choreographer training (no evaluation), shipped behaviours, a fresh VAE."""

    config, params, opt, driver = _choreographer_learner(variant)
    runner = EpisodeRunner(make_env(), 0.0, driver.policy.approach_input_offset)
    return _measure(episodes, _episodes(runner, driver, episodes, BENCH_TRAINING_STREAM,
                                        lambda: a2c_update(config, driver, params, opt)))


def _evaluation(variant: str, episodes: int) -> tuple[float, float]:
    """Env steps/s of a greedy evaluation (lockstep, as training runs it) of a fresh learner."""

    _, _, _, driver = _choreographer_learner(variant)
    runners = [EpisodeRunner(make_env(), 0.0, driver.policy.approach_input_offset)
               for _ in range(min(LOCKSTEP_LANES, episodes))]
    return _measure(episodes, lambda: evaluate(driver, runners, episodes))


def measure_rates(episodes: int) -> Rates:
    """``reproduce --plan``'s calibration: the rates of :class:`~.projection.Rates`, by the bench's own
    measurements on ``episodes`` episodes each (the evaluation on at least one full lockstep batch).

    Training and evaluation are measured on a fresh learner, whose episodes mostly fail early and cost
    less physics per step than a learned one's; so their rate is modelled as the expert's physics per
    step (a whole pick-and-place, as a trained choreographer's episodes are) plus their own measured
    overhead per step (:func:`~.projection.at_task_physics`)."""
    physics, _ = _physics_and_env(episodes)
    _choreographer(FE_VARIANT, 2)  # warm: first calls pay for lazy initialisation
    lanes = max(episodes, LOCKSTEP_LANES)
    return Rates(physics=physics, cloning=_cloning(episodes)[0], recording=_recording(episodes)[0],
                 training_bbrl=at_task_physics(physics, *_choreographer(FE_VARIANT, episodes)),
                 training_vae=at_task_physics(physics, *_choreographer(ENCODER_VARIANT, episodes)),
                 evaluation=at_task_physics(physics, *_evaluation(ENCODER_VARIANT, lanes)), source="calibration")


def _whole_process(episodes: int) -> WholeProcess:
    """A whole ``introspect train-choreographer --episodes N`` process (start-up, evaluations, checkpoints,
    CSVs), wall clock, against the mj_step time of the same work: runs are deterministic, so the same
    run replayed here with timed physics makes exactly the same steps (checked: identical CSVs)."""

    with tempfile.TemporaryDirectory() as tmp:
        config = ChoreographerConfig(episodes=episodes, seed=0)  # the training's own evaluation schedule
        config = replace(config, eval_every=min(config.eval_every, episodes))
        cmd = [sys.executable, "-m", "introspect.cli", "train-choreographer", "--out", f"{tmp}/process",
               "--variant", "bbrl", "--episodes", str(episodes), "--eval-every", str(config.eval_every),
               "--seed", "0", "--json"]
        t = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(f"the timed train-choreographer process failed: {proc.stderr.strip()[-500:]}")
        behaviours = load_behaviours()
        with PhysicsMeter() as meter:
            train_choreographer(config, f"{tmp}/replay", behaviours, progress=False,
                                provenance=Provenance())
        same = all((Path(tmp, "process", f).read_bytes() == Path(tmp, "replay", f).read_bytes())
                   for f in (TRAIN_CSV, EVAL_CSV))
    work = episodes + len(config.evaluation_points()) * config.eval_episodes  # training + evaluation episodes
    return WholeProcess(episodes, work, round(wall, 2), round(meter.seconds, 2), round(meter.seconds / wall, 3),
                        same)


def _warm_worker(hold_s: float) -> None:
    """Import and run a little, then stay busy ``hold_s`` so that the other worker takes the other task."""
    _choreographer("bbrl", 2)
    time.sleep(hold_s)


def _two_processes(episodes: int) -> TwoProcesses:
    """Both measured in the same two warm worker processes, one right after the other: one run alone, then
    two at once (a main-process baseline would differ in more than the core count)."""
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
        list(pool.map(_warm_worker, [1.0, 1.0]))  # each worker imports and runs a little, outside the timing
        t = time.perf_counter()
        pool.submit(_choreographer, "bbrl", episodes).result()
        one = episodes * EPISODE_STEPS / (time.perf_counter() - t)
        t = time.perf_counter()
        rates = [r[0] for r in pool.map(_choreographer, ["bbrl", "bbrl"], [episodes, episodes])]
        two = 2 * episodes * EPISODE_STEPS / (time.perf_counter() - t)
    return TwoProcesses(round(two, 1), round(one, 1), round(two / one, 3), tuple(round(r, 1) for r in rates),
                        os.cpu_count())


def _sweep(preset: str, workers: int) -> SweepMeasure | SweepFailure:
    """A whole ``reproduce`` of ``preset`` into a temporary folder; its summary's sweep cost."""

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        try:
            r = reproduce(SweepConfig(preset, workers=workers), f"{tmp}/sweep", REPORTING, progress=False)
        except UsageError as exc:  # a broken upstream job: the other measurements still stand
            return SweepFailure(preset, workers, str(exc))
        cost = r.analysis.summary.sweep_cost  # the summary the sweep just built
        wall = time.perf_counter() - t  # the report included; the sweep's own wall ends with its last job
    return SweepMeasure(preset, workers, round(wall, 1), cost.wall_seconds if cost else None,
                        cost.busy_core_seconds if cost else None, cost.efficiency if cost else None,
                        cost.physics_ratio if cost else None,
                        {k: b.share for k, b in cost.by_kind.items()} if cost else {}, tuple(r.failed))


def run_bench(config: BenchConfig) -> BenchResult:
    """Every measurement of ``introspect bench`` (see the module docstring). Training and evaluation per
    variant of the paper (the ``bbrl_scaled`` control trains as ``bbrl`` does, plus a standardisation)."""
    config.validate()
    episodes = config.episodes
    torch.set_num_threads(1)
    physics, env_step = _physics_and_env(episodes)
    cloning = Measure.of(physics, *_cloning(episodes))
    recording = Measure.of(physics, *_recording(episodes))
    training, evaluation = {}, {}
    for variant in PAPER_VARIANTS:
        training[variant] = Measure.of(physics, *_choreographer(variant, episodes))
        evaluation[variant] = Measure.of(physics, *_evaluation(variant, episodes))
    result = BenchResult(episodes, round(physics, 1), Measure.of(physics, env_step), cloning, recording, training,
                         evaluation, _two_processes(episodes))
    result = replace(result, projection=_projections(result))
    if config.process_episodes:
        result = replace(result, whole_process_bbrl=_whole_process(config.process_episodes))
    if config.sweep:
        result = replace(result, sweep=_sweep(config.sweep_preset, config.sweep_workers))
    return result


def _projections(result: BenchResult) -> Projections:
    """``reproduce --plan`` of every preset at the rates just measured, on this machine's cores."""
    rates, workers = Rates.from_bench(result, "this bench"), os.cpu_count() or 1
    return Projections(workers, {name: round(project(preset, workers, rates).wall_seconds, 1)
                                 for name, preset in PRESETS.items()})

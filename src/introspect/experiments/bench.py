"""``introspect bench``: training throughput as a ratio to raw MuJoCo stepping.

In this process: (a) physics, only ``mj_step`` (20 sub-steps) timed, under an
expert workload; (b) the bare env step; (c) behaviour cloning and recording activations; (d) choreographer
training and its greedy evaluation (lockstep) per variant. Then (e) two training runs in two worker processes
against one run in the same workers, (f) a whole ``train-choreographer``
process, start-up included, against the physics time of the same work, and (g)
a whole ``reproduce`` sweep of a small preset (smoke by default) on 2 workers:
its efficiency (busy core-seconds / (workers x wall)) and physics ratio (MuJoCo
seconds / (workers x wall)). (a)-(f) are env steps per second, their ratio to (a),
and for (c), (d) and (f) the ratio to the physics time of the same episodes
(``ratio_to_own_physics``: a learner's episodes make other contacts than the
expert's, so their physics costs differ).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

import mujoco
import torch

from introspect.env.expert import ExpertDriver
from introspect.env.runner import (
    BENCH_STREAM,
    BENCH_TRAINING_STREAM,
    EPISODE_STEPS,
    LOCKSTEP_LANES,
    EpisodeRunner,
    EpisodeSeed,
    make_env,
)
from introspect.experiments.presets import PRESETS
from introspect.options import (
    EPISODES_WHY,
    MAX_EPISODES,
    MAX_WORKERS,
    WORKERS_WHY,
    Config,
    episodes_option,
    option,
)
from introspect.rundir import EVAL_CSV, TRAIN_CSV


def _timed_env(phys: list[float] | None = None):
    """An env whose ``mj_step`` calls are timed: returns (env, [seconds in physics]); ``phys``: add to
    this accumulator (several envs, one total)."""
    env = make_env()
    phys = [0.0] if phys is None else phys
    model, data, n = env.model, env.data, env.n_substeps

    def timed_physics(action):
        t = time.perf_counter()
        mujoco.mj_step(model, data, nstep=n)
        phys[0] += time.perf_counter() - t

    env._mujoco_step = timed_physics
    return env, phys


def _physics_and_env(episodes: int) -> tuple[float, float]:
    """Steps/s of mj_step alone and of the env step the runner uses, on the same expert episodes."""
    env, phys = _timed_env()
    runner = EpisodeRunner(env, 0.0)
    step_time = [0.0]
    inner_step = env.fast_step

    def timed_step(action):
        t = time.perf_counter()
        out = inner_step(action)
        step_time[0] += time.perf_counter() - t
        return out

    env.fast_step = timed_step
    driver = ExpertDriver()
    for i in range(episodes):
        runner.run(driver, EpisodeSeed.derive(0, i, BENCH_STREAM))
    steps = episodes * EPISODE_STEPS
    return steps / phys[0], steps / step_time[0]


def _cloning(episodes: int) -> tuple[float, float]:
    from introspect.behaviours.cloning import CloningDriver, _stage_optimizer
    from introspect.behaviours.networks import ReactiveNet

    torch.manual_seed(0)
    net = ReactiveNet()
    env, phys = _timed_env()
    runner = EpisodeRunner(env, 0.0)
    driver = CloningDriver(net, 2, _stage_optimizer(net, 2, 1e-4))
    t = time.perf_counter()
    for i in range(episodes):
        runner.run(driver, EpisodeSeed.derive(0, i, BENCH_TRAINING_STREAM))
    steps = episodes * EPISODE_STEPS
    return steps / (time.perf_counter() - t), steps / phys[0]


def _recording(episodes: int) -> tuple[float, float]:
    """Env steps/s of recording activations (``collect_activations``, the shipped behaviours driving)."""
    import tempfile

    from introspect.experiments.cost import PhysicsMeter
    from introspect.introspection.jobs import RecordingConfig, collect_activations

    with tempfile.TemporaryDirectory() as tmp, PhysicsMeter() as meter:
        t = time.perf_counter()
        collect_activations(None, f"{tmp}/activations.npz", RecordingConfig(episodes=episodes))
        wall = time.perf_counter() - t
    steps = episodes * EPISODE_STEPS
    return steps / wall, steps / meter.seconds


def _choreographer_learner(variant: str):
    """A fresh learner of ``variant`` (a fresh VAE for the VAE variants) on the shipped behaviours."""
    from introspect.behaviours.io import load_behaviours
    from introspect.behaviours.networks import FrozenPolicy
    from introspect.choreographer.train import ChoreographerConfig, ChoreographerDriver, make_learner
    from introspect.introspection.vae import VAE

    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = ChoreographerConfig(variant=variant)
    readout, model, params, opt = make_learner(config, VAE() if variant != "bbrl" else None)
    policy = FrozenPolicy(load_behaviours())
    return config, params, opt, ChoreographerDriver(policy, readout, model, "greedy", learn=True)


def _choreographer(variant: str, episodes: int) -> tuple[float, float]:
    """Env steps/s of choreographer training (no evaluation), shipped behaviours, a fresh VAE."""
    from introspect.choreographer.train import a2c_update

    config, params, opt, driver = _choreographer_learner(variant)
    policy = driver.policy
    env, phys = _timed_env()
    runner = EpisodeRunner(env, 0.0, policy.approach_input_offset)
    t = time.perf_counter()
    for i in range(episodes):
        runner.run(driver, EpisodeSeed.derive(0, i, BENCH_TRAINING_STREAM))
        a2c_update(config, driver, params, opt)
    steps = episodes * EPISODE_STEPS
    return steps / (time.perf_counter() - t), steps / phys[0]


def _evaluation(variant: str, episodes: int) -> tuple[float, float]:
    """Env steps/s of a greedy evaluation (lockstep, as training runs it) of a fresh learner."""
    from introspect.choreographer.train import evaluate

    _, _, _, driver = _choreographer_learner(variant)
    phys = [0.0]
    runners = [EpisodeRunner(_timed_env(phys)[0], 0.0, driver.policy.approach_input_offset)
               for _ in range(min(LOCKSTEP_LANES, episodes))]
    t = time.perf_counter()
    evaluate(driver, runners, episodes)
    steps = episodes * EPISODE_STEPS
    return steps / (time.perf_counter() - t), steps / phys[0]


def _whole_process(episodes: int) -> dict:
    """A whole ``introspect train-choreographer --episodes N`` process (start-up, evaluations, checkpoints,
    CSVs), wall clock, against the mj_step time of the same work: runs are deterministic, so the same
    run replayed here with timed physics makes exactly the same steps (checked: identical CSVs)."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from introspect.behaviours.io import load_behaviours
    from introspect.choreographer.train import ChoreographerConfig, train_choreographer

    with tempfile.TemporaryDirectory() as tmp:
        config = ChoreographerConfig(episodes=episodes, eval_every=min(100, episodes), seed=0)
        cmd = [sys.executable, "-m", "introspect.cli", "train-choreographer", "--out", f"{tmp}/process",
               "--variant", "bbrl", "--episodes", str(episodes), "--eval-every", str(config.eval_every),
               "--seed", "0", "--json"]
        t = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(f"the timed train-choreographer process failed: {proc.stderr.strip()[-500:]}")
        phys = [0.0]
        train_choreographer(config, f"{tmp}/replay", load_behaviours(), progress=False,
                            env_factory=lambda: _timed_env(phys)[0],
                            provenance={"behaviours": None, "vae": None})
        same = all((Path(tmp, "process", f).read_bytes() == Path(tmp, "replay", f).read_bytes())
                   for f in (TRAIN_CSV, EVAL_CSV))
    work = episodes + len(config.evaluation_points()) * config.eval_episodes  # training + evaluation episodes
    return {"episodes": episodes, "episodes_run": work, "wall_s": round(wall, 2), "physics_s": round(phys[0], 2),
            "ratio_to_own_physics": round(phys[0] / wall, 3), "same_work": same}


def _warm_worker(hold_s: float) -> None:
    """Import and run a little, then stay busy ``hold_s`` so that the other worker takes the other task."""
    _choreographer("bbrl", 2)
    time.sleep(hold_s)


def _sweep(preset: str, workers: int) -> dict:
    """A whole ``reproduce`` of ``preset`` into a temporary folder; its ``summary.json``'s sweep cost."""
    import json
    import tempfile

    from introspect.errors import UsageError
    from introspect.experiments.summary import SweepSummary
    from introspect.experiments.sweep import SweepConfig, reproduce

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        try:
            r = reproduce(SweepConfig(preset, workers=workers), f"{tmp}/sweep", progress=False)
        except UsageError as exc:  # a broken upstream job: the other measurements still stand
            return {"preset": preset, "workers": workers, "error": str(exc)}
        with open(r["summary"]) as f:
            cost = SweepSummary.from_json(json.load(f)).sweep_cost
        wall = time.perf_counter() - t  # the report included; the sweep's own wall ends with its last job
    return {"preset": preset, "workers": workers, "wall_s": round(wall, 1),
            "jobs_wall_s": cost.wall_seconds if cost else None, "busy_core_s": cost.busy_core_seconds if cost else None,
            "efficiency": cost.efficiency if cost else None, "physics_ratio": cost.physics_ratio if cost else None,
            "share_by_kind": {k: b.share for k, b in cost.by_kind.items()} if cost else {},
            "failed": r["failed"]}


@dataclass
class BenchConfig(Config):
    episodes: int = episodes_option(40, "episodes per measurement")
    process_episodes: int = option(400, "training episodes of the whole-process measurement (0 skips it)", low=0,
                                   high=MAX_EPISODES, why=EPISODES_WHY)
    sweep: bool = option(True, "skip the sweep measurement", flag="--no-sweep")
    sweep_preset: str = option("smoke", "preset of the sweep measurement: a whole reproduce, its efficiency and "
                               "physics ratio", choices=tuple(PRESETS))
    sweep_workers: int = option(2, "workers of the sweep measurement", low=1, high=MAX_WORKERS, why=WORKERS_WHY)



def run_bench(config: BenchConfig) -> dict:
    """Every measurement of ``introspect bench`` (see the module docstring), as one dict."""
    config.validate()
    episodes, process_episodes, sweep_workers = config.episodes, config.process_episodes, config.sweep_workers
    sweep_preset = config.sweep_preset if config.sweep else None
    torch.set_num_threads(1)
    physics, env_step = _physics_and_env(episodes)
    out: dict = {"episodes_per_measure": episodes, "physics_steps_per_s": round(physics, 1)}

    def add(name: str, sps: float, own_physics: float | None = None) -> None:
        out[name] = {"steps_per_s": round(sps, 1), "ratio_to_physics": round(sps / physics, 3)}
        if own_physics is not None:  # the same episodes' own mj_step time: workloads differ in contacts
            out[name]["ratio_to_own_physics"] = round(sps / own_physics, 3)

    add("env_step", env_step)
    add("behaviour_cloning", *_cloning(episodes))
    add("recording", *_recording(episodes))
    for variant in ("bbrl", "means_fe", "means", "means_logvar", "sample"):
        add(f"choreographer_{variant}", *_choreographer(variant, episodes))
        add(f"evaluation_{variant}", *_evaluation(variant, episodes))
    # Both measured in the same two warm worker processes, one right after the other: one run
    # alone, then two at once (a main-process baseline would differ in more than the core count).
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
        list(pool.map(_warm_worker, [1.0, 1.0]))  # each worker imports and runs a little, outside the timing
        t = time.perf_counter()
        pool.submit(_choreographer, "bbrl", episodes).result()
        one = episodes * EPISODE_STEPS / (time.perf_counter() - t)
        t = time.perf_counter()
        rates = [r[0] for r in pool.map(_choreographer, ["bbrl", "bbrl"], [episodes, episodes])]
        two = 2 * episodes * EPISODE_STEPS / (time.perf_counter() - t)
    out["two_processes"] = {"steps_per_s": round(two, 1), "one_process_steps_per_s": round(one, 1),
                            "speedup_vs_one": round(two / one, 3), "per_process": [round(r, 1) for r in rates],
                            "cores": os.cpu_count()}
    out["projection"] = _projections(out)
    if process_episodes:
        out["whole_process_bbrl"] = _whole_process(process_episodes)
    if sweep_preset:
        out["sweep"] = _sweep(sweep_preset, sweep_workers)
    return out


def _projections(out: dict) -> dict:
    """``reproduce --plan`` of every preset at the rates just measured, on this machine's cores."""
    from introspect.experiments.projection import project, rates_from_measures

    rates, workers = rates_from_measures(out, "this bench"), os.cpu_count() or 1
    return {"workers": workers, **{name: round(project(preset, workers, rates).wall_seconds, 1)
                                   for name, preset in PRESETS.items()}}


def format_bench(out: dict) -> str:
    """The bench result as a table for people (``--json`` prints the dict itself)."""
    lines = [f"raw physics (mj_step, expert episodes): {out['physics_steps_per_s']:.0f} env steps/s",
             f"{'measure':28s} {'steps/s':>9s} {'/ physics':>10s} {'/ own physics':>14s}"]
    for name, row in out.items():
        if isinstance(row, dict) and "ratio_to_physics" in row:
            own = f"{row['ratio_to_own_physics']:.3f}" if "ratio_to_own_physics" in row else "-"
            lines.append(f"{name:28s} {row['steps_per_s']:9.0f} {row['ratio_to_physics']:10.3f} {own:>14s}")
    two = out["two_processes"]
    lines.append(f"2 processes on {two['cores']} cores: {two['steps_per_s']:.0f} steps/s, "
                 f"{two['speedup_vs_one']:.2f}x one process ({two['one_process_steps_per_s']:.0f})")
    if "projection" in out:
        p = out["projection"]
        lines.append(f"projected reproduce wall time on {p['workers']} workers (reproduce --plan at these rates): "
                     + ", ".join(f"{k} {v / 60:.1f} min" for k, v in p.items() if k != "workers"))
    if "whole_process_bbrl" in out:
        w = out["whole_process_bbrl"]
        lines.append(f"whole train-choreographer process, {w['episodes']} episodes ({w['episodes_run']} with "
                     f"evaluations), start-up included: {w['wall_s']:.1f} s wall, {w['physics_s']:.1f} s physics "
                     f"-> {w['ratio_to_own_physics']:.3f}" + ("" if w["same_work"] else " (replay differed!)"))
    if "sweep" in out and "error" in out["sweep"]:
        lines.append(f"reproduce --preset {out['sweep']['preset']}: failed: {out['sweep']['error']}")
    elif "sweep" in out:
        s = out["sweep"]
        kinds = ", ".join(f"{k} {v:.0%}" for k, v in sorted(s["share_by_kind"].items(), key=lambda kv: -kv[1]))
        lines.append(f"reproduce --preset {s['preset']} --workers {s['workers']}: {s['wall_s']:.1f} s wall "
                     f"with the report (jobs {s['jobs_wall_s']:.1f} s), efficiency {s['efficiency']:.3f}, "
                     f"physics ratio {s['physics_ratio']:.3f}; core time: {kinds}"
                     + (f"; FAILED: {s['failed']}" if s["failed"] else ""))
    return "\n".join(lines)

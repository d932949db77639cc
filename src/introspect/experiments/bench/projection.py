"""``introspect reproduce --plan``: how long a preset will take here, before it starts.

The preset's job graph (:func:`~introspect.experiments.sweep.plan.plan`), each job's expected env
steps split by the kind of work that makes them, this machine's rate for each kind (a few
seconds of calibration, or an ``introspect bench --json`` output), and a simulation of the
sweep's own scheduler (the longest chain first, ``workers`` slots) on those durations. It runs
no job and writes nothing.

Assumed, and said in the output: every worker runs at the one-core rates (a machine whose
cores slow each other down, or that is busy with other work, takes longer), and the jobs that
do not step the env (VAE, t-SNE, video) take their cost model's seconds.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from introspect.choreographer import INTERNAL_STATE_VARIANTS
from introspect.errors import UsageError
from introspect.experiments.bench.result import (
    MAX_RATE,
    MIN_RATE,
    BenchResult,
    Measure,
    bench_problem,
    evaluation_key,
    training_key,
)
from introspect.experiments.presets import Preset
from introspect.experiments.sweep.plan import STEP_RATE, STEPS_PER_EPISODE, ChoreographerSpec, Job, JobKind, plan
from introspect.experiments.sweep.schedule import SimulatedLauncher, run_graph
from introspect.loading import InputError, read_json
from introspect.machine import Load

CALIBRATION_EPISODES = 8  # per measured kind: a few seconds in all
MAX_BENCH_BYTES = 1 << 20  # an `introspect bench --json` document is about 4 kB
# What a choreographer job does before its first episode (imports are warm in a worker): loading the
# behaviours and the VAE, and making its environments (one, plus the evaluation's lockstep lanes).
JOB_START_SECONDS = 1.0


# The variants whose bench rows stand for each kind of training (and for the evaluation): the encoder's
# cost is the same for every internal-state variant, that of the FE readouts for bbrl and the control.
FE_VARIANT = "bbrl"
ENCODER_VARIANT = "means_logvar"


@dataclass(frozen=True)
class Rates:
    """Env steps per second of one core here, per kind of work."""

    physics: float  # raw mj_step, for the ratio
    cloning: float
    recording: float
    training_bbrl: float  # choreographer training, FE readouts (bbrl; and the scaled control: no encoder)
    training_vae: float  # choreographer training through the VAE encoder (the internal-state variants)
    evaluation: float  # greedy evaluation in lockstep
    source: str  # "calibration" or the bench file it came from

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "source":
                if not isinstance(self.source, str):
                    raise TypeError(f"Rates.source must be a string, got {type(self.source).__name__}")
                continue
            x = getattr(self, f.name)
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise TypeError(f"Rates.{f.name} must be a number, got {type(x).__name__}")
            if not (math.isfinite(x) and MIN_RATE <= x <= MAX_RATE):
                raise ValueError(f"Rates.{f.name} must be env steps per second from {MIN_RATE:g} to {MAX_RATE:g}, "
                                 f"got {x!r}")

    def training(self, variant: str) -> float:
        return self.training_vae if variant in INTERNAL_STATE_VARIANTS else self.training_bbrl

    @classmethod
    def from_bench(cls, result: BenchResult, source: str) -> Rates:
        """The rates of an ``introspect bench`` result (training and evaluation at the task's physics:
        :func:`at_task_physics`); KeyError if it lacks a variant's row, ValueError or TypeError if a rate
        is out of bounds."""
        physics = float(result.physics_steps_per_s)

        def task(m: Measure) -> float:
            if not m.ratio_to_own_physics:
                return float(m.steps_per_s)
            return at_task_physics(physics, float(m.steps_per_s), float(m.steps_per_s) / m.ratio_to_own_physics)

        return cls(physics=physics, cloning=float(result.behaviour_cloning.steps_per_s),
                   recording=float(result.recording.steps_per_s),
                   training_bbrl=task(result.training[FE_VARIANT]),
                   training_vae=task(result.training[ENCODER_VARIANT]),
                   evaluation=task(result.evaluation[ENCODER_VARIANT]), source=source)


def at_task_physics(physics: float, rate: float, own_physics: float) -> float:
    """Env steps/s of a workload measured at ``rate`` (``own_physics``: its env steps per second of its own
    ``mj_step`` time) had its episodes cost ``physics`` per step, the expert's: its own overhead per step
    plus the expert's physics. A fresh learner's episodes fail early and step cheaply; over a run they
    become whole pick-and-places, whose contacts cost more (measured: a quick sweep's training ran at
    0.75 of the expert's physics rate, where 8 fresh episodes ran at 0.90)."""
    overhead = max(0.0, 1.0 / rate - 1.0 / own_physics)
    return 1.0 / (1.0 / physics + overhead)


def rates_from_bench(path: str | Path) -> Rates:
    """The rates of an ``introspect bench --json`` output, a regular file of at most ``MAX_BENCH_BYTES``
    whose every field is within its bounds (:func:`~.bench_result.bench_problem`); UsageError naming the
    file and what is wrong with it."""
    try:
        doc = read_json(path, "bench file", MAX_BENCH_BYTES)
    except InputError as exc:
        raise UsageError(f"--rates: cannot read {path}: {exc.reason}") from None
    except UsageError as exc:
        raise UsageError(f"--rates: {exc}") from None
    not_bench = f"--rates: {path} is not the output of a recent `introspect bench --json`"
    if (problem := bench_problem(doc)) is not None:
        raise UsageError(f"{not_bench}: {problem}")
    missing = [key for key in (training_key(FE_VARIANT), training_key(ENCODER_VARIANT),
                               evaluation_key(ENCODER_VARIANT)) if key not in doc]
    if missing:
        raise UsageError(f"{not_bench}: it has no {', '.join(missing)}")
    try:
        return Rates.from_bench(BenchResult.from_json(doc), str(path))
    except (ValueError, KeyError, TypeError) as exc:  # an unknown field
        raise UsageError(f"{not_bench} ({exc})") from None


@dataclass
class KindTotal:
    jobs: int = 0
    env_steps: int = 0  # expected env steps (0 for the kinds that do not step the env)
    core_seconds: float = 0.0


@dataclass
class Projection:
    preset: str
    workers: int
    jobs: int
    rates: Rates
    by_kind: dict[str, KindTotal] = field(default_factory=dict)
    wall_seconds: float = 0.0
    critical_path_seconds: float = 0.0  # the longest chain: no number of workers is faster
    load_average: float | None = None  # the machine's 1-minute load as the rates were measured (None: not read)
    cores: int | None = None  # ... and its usable cores
    # a sweep folder resumed: its jobs already finished, and the projected wall time of the rest (None: none)
    jobs_done: int | None = None
    remaining_seconds: float | None = None

    def load(self) -> Load | None:
        return None if self.load_average is None or self.cores is None else Load(self.load_average, self.cores)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def job_seconds(job: Job, rates: Rates) -> float:
    """Projected seconds of one job on one core."""
    if isinstance(job.spec, ChoreographerSpec):
        config = job.spec.config
        train = config.episodes * STEPS_PER_EPISODE
        evaluation = job.expected_steps - train
        return JOB_START_SECONDS + train / rates.training(config.variant) + evaluation / rates.evaluation
    if job.kind is JobKind.BEHAVIOURS:
        return job.expected_steps / rates.cloning
    if job.kind is JobKind.ACTIVATIONS:
        return job.expected_steps / rates.recording
    if job.kind is JobKind.MONITOR:  # greedy episodes, as an evaluation's (the VAE's reading is small beside them)
        return job.expected_steps / rates.evaluation
    return job.expected_steps / STEP_RATE  # step-equivalents of the cost model's seconds


def simulate(jobs: Sequence[Job], seconds: dict[str, float], workers: int,
             done: Collection[str] = frozenset()) -> float:
    """The wall time of the sweep's own scheduler (:func:`~.schedule.run_graph`) on these durations
    and ``workers`` slots, in simulated time: nothing runs. ``done``: the keys of jobs already finished
    (skipped, as the sweep skips them)."""
    clock = SimulatedLauncher(workers, lambda job: seconds[job.key])
    run_graph(jobs, Path(), clock, is_done=lambda job: job.key in done)
    return clock.now


def project(preset: Preset, workers: int, rates: Rates, done: Collection[str] | None = None) -> Projection:
    """The projection of ``preset`` on ``workers`` workers at ``rates``; with ``done`` (the keys of the jobs a
    sweep folder has finished), also what remains."""
    jobs = plan(preset).jobs
    seconds = {j.key: job_seconds(j, rates) for j in jobs}
    p = Projection(preset.name, workers, len(jobs), rates)
    for j in jobs:
        kind = p.by_kind.setdefault(j.kind.value, KindTotal())
        kind.jobs += 1
        kind.env_steps += j.expected_steps if j.kind.steps_env and j.kind is not JobKind.VIDEO else 0
        kind.core_seconds += seconds[j.key]
    p.wall_seconds = simulate(jobs, seconds, workers)
    p.critical_path_seconds = simulate(jobs, seconds, len(jobs))
    if done is not None:
        p.jobs_done = sum(j.key in done for j in jobs)
        p.remaining_seconds = simulate(jobs, seconds, workers, done)
    return p


def remaining_seconds(preset: Preset, workers: int, rates: Rates, done: Collection[str]) -> float:
    """The projected wall time of the jobs of ``preset`` not in ``done`` (job keys) on ``workers`` workers:
    what a sweep resumed with those finished has left."""
    jobs = plan(preset).jobs
    return simulate(jobs, {j.key: job_seconds(j, rates) for j in jobs}, workers, done)


def duration_text(seconds: float) -> str:
    """A projected time as ``--plan`` writes it: ``12.5 min``, ``1 h 05 min``."""
    m = round(seconds / 60)
    return f"{m // 60} h {m % 60:02d} min" if m >= 60 else f"{seconds / 60:.1f} min"


def format_projection(p: Projection) -> str:
    """What ``introspect reproduce --plan`` prints.

    Args:
        p: a preset's projection (:func:`~introspect.experiments.jobs.plan_sweep`).

    Returns:
        Lines of text: jobs, env steps and core time per kind of job, the rates used, the projected wall time.
    """
    r = p.rates
    lines = [f"preset {p.preset}: {p.jobs} jobs",
             f"{'kind':14s} {'jobs':>5s} {'env steps':>12s} {'core time':>12s}"]
    for kind, t in p.by_kind.items():
        steps = f"{t.env_steps:,}" if t.env_steps else "-"
        lines.append(f"{kind:14s} {t.jobs:5d} {steps:>12s} {duration_text(t.core_seconds):>12s}")
    total = sum(t.core_seconds for t in p.by_kind.values())
    steps_all = sum(t.env_steps for t in p.by_kind.values())
    lines.append(f"{'all':14s} {p.jobs:5d} {steps_all:>12,} {duration_text(total):>12s}")
    lines.append(f"rates here, env steps/s on one core ({r.source}): physics {r.physics:.0f}, cloning {r.cloning:.0f}, "
                 f"recording {r.recording:.0f}, training {r.training_bbrl:.0f} (bbrl) / {r.training_vae:.0f} (VAE "
                 f"variants), evaluation {r.evaluation:.0f}")
    lines.append(f"projected wall time on {p.workers} worker{'s' * (p.workers != 1)}: "
                 f"{duration_text(p.wall_seconds)} (its longest chain alone: "
                 f"{duration_text(p.critical_path_seconds)}); assumes each worker has a core of its own at these rates")
    if p.jobs_done is not None and p.remaining_seconds is not None:
        lines.append(f"its sweep folder has {p.jobs_done} of the {p.jobs} jobs done: the other {p.jobs - p.jobs_done} "
                     f"are projected at {duration_text(p.remaining_seconds)} on {p.workers} "
                     f"worker{'s' * (p.workers != 1)}")
    note = busy_note(p.load())
    if note:
        lines.append(note)
    return "\n".join(lines)


def busy_note(load: Load | None) -> str | None:
    """A sentence when other work shares the cores: what that does to a projection (None on quiet cores)."""
    if load is None or not load.busy:
        return None
    return (f"the machine is busy ({load.text()}): rates measured now are lower than on quiet cores, so this "
            "projection is longer, and the sweep runs slower for as long as the other work lasts")


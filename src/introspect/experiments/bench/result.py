"""What ``introspect bench`` measured (:class:`BenchResult`, :mod:`~.bench` measures it): its ``--json``
document (``to_json``; ``reproduce --plan --rates FILE`` reads one back with ``from_json``) and its table
for people (:func:`format_bench`). A document read back is checked field by field first
(:func:`bench_problem`): every number finite and of its field's type, a rate of env steps per second from
``MIN_RATE`` to ``MAX_RATE``, a count at least 1, any other measure at least 0.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Union

from introspect.choreographer import VARIANTS
from introspect.records import REST, JSONRecord, optional_field

# env steps per second that a measurement on any machine can be: a step is a MuJoCo step of the Fetch arm
MIN_RATE, MAX_RATE = 1e-3, 1e9
MAX_COUNT = 10**9  # episodes, workers, cores
RATE = {"rate": True}  # field metadata: env steps per second, from MIN_RATE to MAX_RATE


@dataclass(frozen=True)
class Measure(JSONRecord):
    """One workload's env steps per second, and its ratio to raw physics (the expert's episodes) and, where
    measured, to the physics time of its own episodes."""

    steps_per_s: float = field(metadata=RATE)
    ratio_to_physics: float
    ratio_to_own_physics: float | None = optional_field()

    @classmethod
    def of(cls, physics: float, rate: float, own_physics: float | None = None) -> Measure:
        """From unrounded rates (env steps/s): the workload's, raw physics', its own physics'."""
        return cls(round(rate, 1), round(rate / physics, 3),
                   None if own_physics is None else round(rate / own_physics, 3))


@dataclass(frozen=True)
class TwoProcesses(JSONRecord):
    """Two training runs at once in two warm workers, against one run alone in the same workers."""

    steps_per_s: float = field(metadata=RATE)
    one_process_steps_per_s: float = field(metadata=RATE)
    speedup_vs_one: float
    per_process: tuple[float, ...] = field(metadata=RATE)
    cores: int | None


@dataclass(frozen=True)
class Projections(JSONRecord):
    """``reproduce --plan`` of every preset at the bench's rates on ``workers``: its wall seconds per preset
    (in the JSON, a key per preset beside ``workers``)."""

    workers: int
    wall_seconds: dict[str, float] = field(default_factory=dict, metadata=REST)


@dataclass(frozen=True)
class WholeProcess(JSONRecord):
    """A whole ``train-choreographer`` process (bbrl) against the physics time of its replay."""

    episodes: int
    episodes_run: int  # training + evaluation episodes
    wall_s: float
    physics_s: float
    ratio_to_own_physics: float
    same_work: bool  # the replay wrote the same CSVs


@dataclass(frozen=True)
class SweepMeasure(JSONRecord):
    """A whole ``reproduce`` of a small preset: its ``summary.json``'s sweep cost (None where it has none)."""

    preset: str
    workers: int
    wall_s: float  # the report included
    jobs_wall_s: float | None
    busy_core_s: float | None
    efficiency: float | None
    physics_ratio: float | None
    share_by_kind: dict[str, float]
    failed: tuple[str, ...]


@dataclass(frozen=True)
class SweepFailure(JSONRecord):
    """The sweep measurement's sweep ended with a broken upstream job: the other measurements still stand."""

    preset: str
    workers: int
    error: str


def training_key(variant: str) -> str:
    """The JSON key of a variant's training row."""
    return f"choreographer_{variant}"


def evaluation_key(variant: str) -> str:
    """The JSON key of a variant's evaluation row."""
    return f"evaluation_{variant}"


@dataclass(frozen=True)
class BenchResult:
    """Every measurement of ``introspect bench``. Its JSON (:meth:`to_json`) keeps the keys of the untyped
    dict it replaced: a row per workload (``choreographer_<variant>``, ``evaluation_<variant>``), the
    optional sections only when measured; an older file (without ``projection``) still reads."""

    episodes_per_measure: int
    physics_steps_per_s: float = field(metadata=RATE)
    env_step: Measure
    behaviour_cloning: Measure
    recording: Measure
    training: dict[str, Measure]  # per variant: choreographer training
    evaluation: dict[str, Measure]  # per variant: its greedy evaluation, in lockstep
    two_processes: TwoProcesses
    projection: Projections | None = None
    whole_process_bbrl: WholeProcess | None = None
    sweep: SweepMeasure | SweepFailure | None = None

    def measures(self) -> dict[str, Measure]:
        """Every workload's row, by its JSON key, in the order measured."""
        rows = {"env_step": self.env_step, "behaviour_cloning": self.behaviour_cloning, "recording": self.recording}
        for v in dict.fromkeys([*self.training, *self.evaluation]):
            if v in self.training:
                rows[training_key(v)] = self.training[v]
            if v in self.evaluation:
                rows[evaluation_key(v)] = self.evaluation[v]
        return rows

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"episodes_per_measure": self.episodes_per_measure,
                               "physics_steps_per_s": self.physics_steps_per_s}
        out |= {k: m.to_json() for k, m in self.measures().items()}
        out["two_processes"] = self.two_processes.to_json()
        for name in ("projection", "whole_process_bbrl", "sweep"):
            if (section := getattr(self, name)) is not None:
                out[name] = section.to_json()
        return out

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> BenchResult:
        """A ``--json`` document; ValueError naming the field if it is not one (:func:`bench_problem`)."""
        if (problem := bench_problem(doc)) is not None:
            raise ValueError(f"BenchResult: {problem}")
        training = {v: Measure.from_json(doc[training_key(v)]) for v in VARIANTS if training_key(v) in doc}
        evaluation = {v: Measure.from_json(doc[evaluation_key(v)]) for v in VARIANTS if evaluation_key(v) in doc}
        optional = ("projection", "whole_process_bbrl")
        known = {"episodes_per_measure", "physics_steps_per_s", "env_step", "behaviour_cloning", "recording",
                 "two_processes", "sweep", *optional, *map(training_key, training), *map(evaluation_key, evaluation)}
        if unknown := sorted(set(doc) - known):
            raise ValueError(f"BenchResult: unknown field(s) {', '.join(unknown)}")
        sweep = doc.get("sweep")
        return cls(
            episodes_per_measure=int(doc["episodes_per_measure"]),
            physics_steps_per_s=float(doc["physics_steps_per_s"]),
            env_step=Measure.from_json(doc["env_step"]), behaviour_cloning=Measure.from_json(doc["behaviour_cloning"]),
            recording=Measure.from_json(doc["recording"]), training=training, evaluation=evaluation,
            two_processes=TwoProcesses.from_json(doc["two_processes"]),
            projection=None if doc.get("projection") is None else Projections.from_json(doc["projection"]),
            whole_process_bbrl=(None if doc.get("whole_process_bbrl") is None
                                else WholeProcess.from_json(doc["whole_process_bbrl"])),
            sweep=None if sweep is None else (SweepFailure if "error" in sweep else SweepMeasure).from_json(sweep))


def _number_problem(kind: type, value: Any, rate: bool) -> str | None:
    """Why ``value`` is not a number of type ``kind`` (int or float) within its bounds, or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float) if kind is float else int):
        return "a whole number" if kind is int else "a number"
    if kind is int:
        return None if 1 <= value <= MAX_COUNT else f"a whole number from 1 to {MAX_COUNT:g}"
    try:
        x = float(value)
    except OverflowError:  # an int beyond any float
        x = math.inf
    if rate:
        return None if MIN_RATE <= x <= MAX_RATE else f"env steps per second from {MIN_RATE:g} to {MAX_RATE:g}"
    return None if math.isfinite(x) and x >= 0 else "a finite number, at least 0"


def _problem(tp: Any, value: Any, where: str, rate: bool = False) -> str | None:
    """Why ``value`` (parsed JSON) cannot be of type ``tp`` (a record, a list, a dict, optional, a scalar), as
    one line naming the field ``where``, or None."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _problem(inner[0], value, where, rate) if len(inner) == 1 else f"{where} is of no known kind"
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            return f"{where} must be an object, got {reprlib.repr(value)}"
        hints = typing.get_type_hints(tp)
        inside = f"{where}." if where else ""
        if not any(f.metadata.get("rest") for f in dataclasses.fields(tp)):
            if unknown := sorted(set(value) - {f.name for f in dataclasses.fields(tp)}):
                return f"{inside}{', '.join(map(str, unknown))}: unknown field(s)"
        for f in dataclasses.fields(tp):
            if f.metadata.get("rest"):  # the other keys of an open record
                named = {g.name for g in dataclasses.fields(tp) if g is not f}
                rest = {k: v for k, v in value.items() if k not in named}
                problem = _problem(hints[f.name], rest, where)
            elif f.name not in value:
                no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
                problem = f"{inside}{f.name} is missing" if no_default else None
            else:
                problem = _problem(hints[f.name], value[f.name], f"{inside}{f.name}", bool(f.metadata.get("rate")))
            if problem is not None:
                return problem
        return None
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return f"{where} must be a list, got {reprlib.repr(value)}"
        return next((p for i, v in enumerate(value) if (p := _problem(args[0], v, f"{where}[{i}]", rate))), None)
    if origin is dict:
        if not isinstance(value, Mapping):
            return f"{where} must be an object, got {reprlib.repr(value)}"
        return next((p for k, v in value.items() if (p := _problem(args[1], v, f"{where}.{k}" if where else k, rate))),
                    None)
    if tp in (int, float):
        kind = _number_problem(tp, value, rate)
        return None if kind is None else f"{where} must be {kind}, got {reprlib.repr(value)}"
    if tp is bool and not isinstance(value, bool):
        return f"{where} must be true or false, got {reprlib.repr(value)}"
    if tp is str and not isinstance(value, str):
        return f"{where} must be a string, got {reprlib.repr(value)}"
    return None


def bench_problem(doc: Any) -> str | None:
    """Why ``doc`` (parsed JSON) is not an ``introspect bench --json`` document, as one line naming the field,
    or None: a field missing or unknown, or a value of another type or out of its bounds."""
    if not isinstance(doc, Mapping):
        return f"expected an object, got {reprlib.repr(doc)}"
    hints = typing.get_type_hints(BenchResult)
    rows = {training_key(v): Measure for v in VARIANTS} | {evaluation_key(v): Measure for v in VARIANTS}
    fields = {f.name: f for f in dataclasses.fields(BenchResult)}
    sections = ("episodes_per_measure", "physics_steps_per_s", "env_step", "behaviour_cloning", "recording",
                "two_processes", "projection", "whole_process_bbrl")
    for name in sections:
        if name not in doc:
            if fields[name].default is dataclasses.MISSING:
                return f"{name} is missing"
        elif problem := _problem(hints[name], doc[name], name, bool(fields[name].metadata.get("rate"))):
            return problem
    for name, value in doc.items():
        if name in rows and (problem := _problem(Measure, value, name)):
            return problem
    if unknown := sorted(set(doc) - {*sections, "sweep", *rows}, key=str):
        return f"unknown field(s) {', '.join(map(str, unknown))}"
    sweep = doc.get("sweep")
    if sweep is not None:
        if not isinstance(sweep, Mapping):
            return f"sweep must be an object, got {reprlib.repr(sweep)}"
        return _problem(SweepFailure if "error" in sweep else SweepMeasure, sweep, "sweep")
    return None


def format_bench(result: BenchResult) -> str:
    """The bench result as a table for people (``--json`` prints :meth:`BenchResult.to_json`)."""
    lines = [f"raw physics (mj_step, expert episodes): {result.physics_steps_per_s:.0f} env steps/s",
             f"{'measure':28s} {'steps/s':>9s} {'/ physics':>10s} {'/ own physics':>14s}"]
    for name, row in result.measures().items():
        own = "-" if row.ratio_to_own_physics is None else f"{row.ratio_to_own_physics:.3f}"
        lines.append(f"{name:28s} {row.steps_per_s:9.0f} {row.ratio_to_physics:10.3f} {own:>14s}")
    two = result.two_processes
    lines.append(f"2 processes on {two.cores} cores: {two.steps_per_s:.0f} steps/s, "
                 f"{two.speedup_vs_one:.2f}x one process ({two.one_process_steps_per_s:.0f})")
    if (p := result.projection) is not None:
        lines.append(f"projected reproduce wall time on {p.workers} workers (reproduce --plan at these rates): "
                     + ", ".join(f"{k} {v / 60:.1f} min" for k, v in p.wall_seconds.items()))
    if (w := result.whole_process_bbrl) is not None:
        lines.append(f"whole train-choreographer process, {w.episodes} episodes ({w.episodes_run} with "
                     f"evaluations), start-up included: {w.wall_s:.1f} s wall, {w.physics_s:.1f} s physics "
                     f"-> {w.ratio_to_own_physics:.3f}" + ("" if w.same_work else " (replay differed!)"))
    if isinstance(s := result.sweep, SweepFailure):
        lines.append(f"reproduce --preset {s.preset}: failed: {s.error}")
    elif s is not None:
        kinds = ", ".join(f"{k} {v:.0%}" for k, v in sorted(s.share_by_kind.items(), key=lambda kv: -kv[1]))
        lines.append(f"reproduce --preset {s.preset} --workers {s.workers}: {s.wall_s:.1f} s wall "
                     f"with the report (jobs {s.jobs_wall_s:.1f} s), efficiency {s.efficiency:.3f}, "
                     f"physics ratio {s.physics_ratio:.3f}; core time: {kinds}"
                     + (f"; FAILED: {list(s.failed)}" if s.failed else ""))
    return "\n".join(lines)

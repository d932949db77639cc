"""What ``introspect bench`` measured (:class:`BenchResult`, :mod:`~.bench` measures it): its ``--json``
document (``to_json``; ``reproduce --plan --rates FILE`` reads one back with ``from_json``) and its table
for people (:func:`format_bench`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from introspect.choreographer import VARIANTS
from introspect.records import REST, JSONRecord, optional_field


@dataclass(frozen=True)
class Measure(JSONRecord):
    """One workload's env steps per second, and its ratio to raw physics (the expert's episodes) and, where
    measured, to the physics time of its own episodes."""

    steps_per_s: float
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

    steps_per_s: float
    one_process_steps_per_s: float
    speedup_vs_one: float
    per_process: tuple[float, ...]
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


def _training_key(variant: str) -> str:
    return f"choreographer_{variant}"


def _evaluation_key(variant: str) -> str:
    return f"evaluation_{variant}"


@dataclass(frozen=True)
class BenchResult:
    """Every measurement of ``introspect bench``. Its JSON (:meth:`to_json`) keeps the keys of the untyped
    dict it replaced: a row per workload (``choreographer_<variant>``, ``evaluation_<variant>``), the
    optional sections only when measured; an older file (without ``projection``) still reads."""

    episodes_per_measure: int
    physics_steps_per_s: float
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
                rows[_training_key(v)] = self.training[v]
            if v in self.evaluation:
                rows[_evaluation_key(v)] = self.evaluation[v]
        return rows

    def to_json(self) -> dict:
        out: dict[str, Any] = {"episodes_per_measure": self.episodes_per_measure,
                               "physics_steps_per_s": self.physics_steps_per_s}
        out |= {k: m.to_json() for k, m in self.measures().items()}
        out["two_processes"] = self.two_processes.to_json()
        for name in ("projection", "whole_process_bbrl", "sweep"):
            if (section := getattr(self, name)) is not None:
                out[name] = section.to_json()
        return out

    @classmethod
    def from_json(cls, doc: Mapping) -> BenchResult:
        """A ``--json`` document; KeyError, TypeError or ValueError if it is not one."""
        if not isinstance(doc, Mapping):
            raise ValueError(f"BenchResult: expected an object, got {type(doc).__name__}")
        training = {v: Measure.from_json(doc[_training_key(v)]) for v in VARIANTS if _training_key(v) in doc}
        evaluation = {v: Measure.from_json(doc[_evaluation_key(v)]) for v in VARIANTS if _evaluation_key(v) in doc}
        optional = {"projection": Projections, "whole_process_bbrl": WholeProcess}
        known = {"episodes_per_measure", "physics_steps_per_s", "env_step", "behaviour_cloning", "recording",
                 "two_processes", "sweep", *optional, *map(_training_key, training), *map(_evaluation_key, evaluation)}
        if unknown := sorted(set(doc) - known):
            raise ValueError(f"BenchResult: unknown field(s) {', '.join(unknown)}")
        sweep = doc.get("sweep")
        return cls(
            episodes_per_measure=int(doc["episodes_per_measure"]),
            physics_steps_per_s=float(doc["physics_steps_per_s"]),
            env_step=Measure.from_json(doc["env_step"]), behaviour_cloning=Measure.from_json(doc["behaviour_cloning"]),
            recording=Measure.from_json(doc["recording"]), training=training, evaluation=evaluation,
            two_processes=TwoProcesses.from_json(doc["two_processes"]),
            **{name: tp.from_json(doc[name]) if doc.get(name) is not None else None for name, tp in optional.items()},
            sweep=None if sweep is None else (SweepFailure if "error" in sweep else SweepMeasure).from_json(sweep))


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

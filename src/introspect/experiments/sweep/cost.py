"""Where a sweep's time goes: one physics timer (shared with ``bench``), each job's cost, the sweep's.

Each finished job's :class:`JobCost` goes to ``costs/<job key>.json`` and each session's workers and
wall time to ``costs/sweep.json``: one folder beside the artifacts, not inside them (the done-files
are other commands' artifacts, and a run folder is checked on resume).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from introspect.env.fetch_rot import FetchPickAndPlaceRotEnv
from introspect.errors import UsageError
from introspect.experiments.layout import SweepLayout
from introspect.experiments.sweep.plan import JobKind, JobStatus
from introspect.fileio import atomic_write_json
from introspect.loading import read_json, read_json_dict
from introspect.records import OMIT_NONE


class PhysicsMeter:
    """Counts and times every MuJoCo step of :class:`FetchPickAndPlaceRotEnv` made in this process
    while active: ``steps`` env steps (each ``n_substeps`` sub-steps in one ``mj_step`` call) and
    ``seconds`` inside ``mj_step``. Two ``perf_counter`` calls per env step (~0.1 µs against
    ~600 µs of physics): negligible, measured in the README. The sweep's jobs and every
    measurement of ``introspect bench`` are timed by it. An instance that replaces
    ``_mujoco_step`` on itself is not counted."""

    def __init__(self) -> None:
        self.steps = 0
        self.seconds = 0.0
        self._saved: Any = None

    def __enter__(self) -> PhysicsMeter:
        mj_step, clock, meter = mujoco.mj_step, time.perf_counter, self

        # what gymnasium-robotics' MujocoRobotEnv._mujoco_step does, timed
        def _mujoco_step(env: FetchPickAndPlaceRotEnv, action: np.ndarray) -> None:
            t = clock()
            mj_step(env.model, env.data, nstep=env.n_substeps)
            meter.seconds += clock() - t
            meter.steps += 1

        env_class = FetchPickAndPlaceRotEnv
        self._class, self._saved = env_class, env_class.__dict__.get("_mujoco_step")
        env_class._mujoco_step = _mujoco_step
        return self

    def __exit__(self, *exc: object) -> None:
        if self._saved is None:
            del self._class._mujoco_step
        else:
            self._class._mujoco_step = self._saved


@dataclass(frozen=True)
class JobCost:
    """What one job cost: wall and CPU seconds of its process, env steps and the seconds in MuJoCo
    (``physics_seconds`` None for the kinds that do not step the env)."""

    key: str
    kind: JobKind
    status: JobStatus
    wall_seconds: float
    cpu_seconds: float
    env_steps: int
    physics_seconds: float | None
    expected_steps: int
    started: float = 0.0  # Unix time
    pid: int = 0
    host: str = ""

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "kind": self.kind.value, "status": self.status.value}

    @classmethod
    def from_json(cls, d: Any, where: str = "job cost") -> JobCost:
        """A cost record as written by :meth:`to_json` (keys it does not know are ignored); a
        UsageError naming ``where`` if it is not one."""
        names = {f.name for f in fields(cls)}
        try:
            kw = {k: v for k, v in d.items() if k in names}
            kw["kind"], kw["status"] = JobKind(kw["kind"]), JobStatus(kw["status"])
            cost = cls(**kw)
        except (AttributeError, KeyError, TypeError, ValueError):
            raise UsageError(f"{where} is not a job cost record") from None
        if not all(isinstance(getattr(cost, n), (int, float)) for n in ("wall_seconds", "cpu_seconds", "env_steps")):
            raise UsageError(f"{where} is not a job cost record (a count or time is not a number)")
        return cost


@dataclass
class SweepSession:
    """One session of a sweep (a resumed sweep has several): its workers and wall time."""

    workers: int
    wall_seconds: float
    start_time: float  # Unix time
    started: str  # the same, for people

    @classmethod
    def from_json(cls, d: Any, where: str = "sweep log") -> SweepSession:
        try:
            s = cls(**{f.name: d[f.name] for f in fields(cls)})
        except (KeyError, TypeError):
            raise UsageError(f"{where}: a session is not a record of workers and wall time") from None
        if not isinstance(s.workers, int) or not isinstance(s.wall_seconds, (int, float)):
            raise UsageError(f"{where}: a session's workers or wall time is not a number")
        return s


def read_sessions(path: Path) -> list[SweepSession]:
    """The sessions of the sweep log at ``path`` ([] if there is none yet)."""
    if not path.exists():
        return []
    sessions = read_json_dict(path, "sweep log").get("sessions", [])
    if not isinstance(sessions, list):
        raise UsageError(f"sweep log {path}: its sessions are not a list")
    return [SweepSession.from_json(s, f"sweep log {path}") for s in sessions]


@dataclass
class KindCost:
    count: int = 0
    core_seconds: float = 0.0
    share: float = 0.0  # of the sweep's busy core-seconds
    env_steps: int = 0


@dataclass
class SweepCost:
    """Busy core-seconds (the jobs' wall time) against ``workers x wall`` of every session (a resumed
    sweep adds up), MuJoCo's share of it, and per kind of job its count, core-seconds, share, env steps."""

    workers: int
    wall_seconds: float
    busy_core_seconds: float
    efficiency: float | None
    physics_seconds: float
    physics_ratio: float | None
    by_kind: dict[str, KindCost] = field(default_factory=dict)
    # the sessions it ran in (each start counts); None, and not written: a summary from before the count
    sessions: int | None = field(default=None, metadata=OMIT_NONE)


class SweepLog:
    """Writes each finished job's cost, and this session's workers and wall time (kept current
    after every job, so a killed sweep's time is counted too)."""

    def __init__(self, root: Path, workers: int, start: float | None = None):
        self.layout, self.start = SweepLayout(Path(root)), time.time() if start is None else start
        self.sessions = [*read_sessions(self.layout.sweep_log), SweepSession(
            workers, 0.0, round(self.start, 3), datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"))]

    def job_finished(self, cost: JobCost | None) -> None:
        if cost is not None:
            atomic_write_json(self.layout.cost(cost.key), cost.to_json())
        self.save()

    def save(self) -> None:
        self.sessions[-1].wall_seconds = round(time.time() - self.start, 2)
        atomic_write_json(self.layout.sweep_log, {"sessions": [asdict(s) for s in self.sessions]})


def sweep_cost(root: Path, job_keys: list[str]) -> SweepCost | None:
    """The sweep's cost from ``costs/`` (the jobs of ``job_keys`` that ran); None before any job ran."""
    where = SweepLayout(Path(root))
    costs = [JobCost.from_json(read_json(p, "job cost"), f"job cost {p}") for p in map(where.cost, job_keys)
             if p.exists()]
    sessions = read_sessions(where.sweep_log)
    if not costs or not sessions:
        return None
    wall = sum(s.wall_seconds for s in sessions)
    capacity = sum(s.workers * s.wall_seconds for s in sessions)
    busy = sum(c.wall_seconds for c in costs)
    physics = sum(c.physics_seconds or 0.0 for c in costs)
    by_kind: dict[str, KindCost] = {}
    for c in costs:
        k = by_kind.setdefault(c.kind.value, KindCost())
        k.count += 1
        k.core_seconds += c.wall_seconds
        k.env_steps += c.env_steps
    for k in by_kind.values():
        k.share = round(k.core_seconds / busy, 4) if busy else 0.0
        k.core_seconds = round(k.core_seconds, 1)
    return SweepCost(workers=sessions[-1].workers, wall_seconds=round(wall, 1), busy_core_seconds=round(busy, 1),
                     efficiency=round(busy / capacity, 4) if capacity else None, physics_seconds=round(physics, 1),
                     physics_ratio=round(physics / capacity, 4) if capacity else None, by_kind=by_kind,
                     sessions=len(sessions))

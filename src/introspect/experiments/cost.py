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

from introspect.experiments.layout import SweepLayout
from introspect.fileio import atomic_write_json, read_json, read_json_dict


class PhysicsMeter:
    """Counts and times every MuJoCo step of :class:`FetchPickAndPlaceRotEnv` made in this process
    while active: ``steps`` env steps (each ``n_substeps`` sub-steps in one ``mj_step`` call) and
    ``seconds`` inside ``mj_step``. Two ``perf_counter`` calls per env step (~0.1 µs against
    ~600 µs of physics): negligible, measured in the README. Instances that replace
    ``_mujoco_step`` themselves (the bench's timed env) are not counted."""

    def __init__(self) -> None:
        self.steps = 0
        self.seconds = 0.0
        self._saved: Any = None

    def __enter__(self) -> "PhysicsMeter":
        import mujoco

        from introspect.env.fetch_rot import FetchPickAndPlaceRotEnv as env_class

        mj_step, clock, meter = mujoco.mj_step, time.perf_counter, self

        def _mujoco_step(env, action):  # what gymnasium-robotics' MujocoRobotEnv._mujoco_step does, timed
            t = clock()
            mj_step(env.model, env.data, nstep=env.n_substeps)
            meter.seconds += clock() - t
            meter.steps += 1

        self._class, self._saved = env_class, env_class.__dict__.get("_mujoco_step")
        env_class._mujoco_step = _mujoco_step
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is None:
            del self._class._mujoco_step
        else:
            self._class._mujoco_step = self._saved


@dataclass(frozen=True)
class JobCost:
    """What one job cost: wall and CPU seconds of its process, env steps and the seconds in MuJoCo
    (``physics_seconds`` None for the kinds that do not step the env)."""

    key: str
    kind: str
    status: str
    wall_seconds: float
    cpu_seconds: float
    env_steps: int
    physics_seconds: float | None
    expected_steps: int
    started: float = 0.0  # Unix time
    pid: int = 0
    host: str = ""

    def to_json(self) -> dict:
        return {**asdict(self), "kind": str(getattr(self.kind, "value", self.kind))}

    @classmethod
    def from_json(cls, d: dict) -> "JobCost":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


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

    def to_json(self) -> dict:
        return asdict(self)


class SweepLog:
    """Writes each finished job's cost, and this session's workers and wall time (kept current
    after every job, so a killed sweep's time is counted too)."""

    def __init__(self, root: Path, workers: int, start: float | None = None):
        self.layout, self.start = SweepLayout(Path(root)), time.time() if start is None else start
        path = self.layout.sweep_log
        old = read_json_dict(path, "sweep log").get("sessions", []) if path.exists() else []
        if not isinstance(old, list):
            old = []
        self.sessions = [*old, {"workers": workers, "wall_seconds": 0.0, "start_time": round(self.start, 3),
                                "started": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")}]

    def job_finished(self, cost: JobCost | None) -> None:
        if cost is not None:
            atomic_write_json(self.layout.cost(cost.key), cost.to_json())
        self.save()

    def save(self) -> None:
        self.sessions[-1]["wall_seconds"] = round(time.time() - self.start, 2)
        atomic_write_json(self.layout.sweep_log, {"sessions": self.sessions})


def sweep_cost(root: Path, job_keys: list[str]) -> SweepCost | None:
    """The sweep's cost from ``costs/`` (the jobs of ``job_keys`` that ran); None before any job ran."""
    where = SweepLayout(Path(root))
    costs = [JobCost.from_json(read_json(p, "job cost")) for p in map(where.cost, job_keys) if p.exists()]
    log = where.sweep_log
    sessions = read_json(log, "sweep log").get("sessions", []) if log.exists() else []
    if not costs or not sessions:
        return None
    wall = sum(s["wall_seconds"] for s in sessions)
    capacity = sum(s["workers"] * s["wall_seconds"] for s in sessions)
    busy = sum(c.wall_seconds for c in costs)
    physics = sum(c.physics_seconds or 0.0 for c in costs)
    by_kind: dict[str, KindCost] = {}
    for c in costs:
        k = by_kind.setdefault(c.kind, KindCost())
        k.count += 1
        k.core_seconds += c.wall_seconds
        k.env_steps += c.env_steps
    for k in by_kind.values():
        k.share = round(k.core_seconds / busy, 4) if busy else 0.0
        k.core_seconds = round(k.core_seconds, 1)
    return SweepCost(workers=sessions[-1]["workers"], wall_seconds=round(wall, 1), busy_core_seconds=round(busy, 1),
                     efficiency=round(busy / capacity, 4) if capacity else None, physics_seconds=round(physics, 1),
                     physics_ratio=round(physics / capacity, 4) if capacity else None, by_kind=by_kind)

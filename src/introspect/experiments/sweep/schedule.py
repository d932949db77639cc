"""What runs when: the jobs not yet done, as a dependency graph, on a launcher's slots.

A job is submitted as soon as all its ``needs`` are complete (done before, or finished now)
and a slot is free; among ready jobs the one heading the longest chain of expected steps
goes first (:func:`critical_path`; for the runs, which nothing but the video needs, that is
the run with the most ``expected_steps``; ties: plan order). Plain longest-first would leave
the smallest upstream job (an activation recording) to the end, and its VAE and runs after
it, with one core idle.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from graphlib import TopologicalSorter
from pathlib import Path
from typing import TYPE_CHECKING

from introspect.experiments.sweep.execute import JobReturn, JobStatus
from introspect.experiments.sweep.plan import Job

if TYPE_CHECKING:  # for the annotation only: the launchers are the caller's to import
    from introspect.experiments.sweep.launchers import Launcher


def critical_path(jobs: Sequence[Job]) -> dict[str, int]:
    """Per job, the expected steps of the longest chain of jobs that starts with it: its own plus
    the largest of its dependants'. For a job nothing needs, its own expected steps."""
    children: dict[str, list[str]] = {j.key: [] for j in jobs}
    for j in jobs:
        for n in j.needs:
            if n in children:
                children[n].append(j.key)
    steps = {j.key: j.expected_steps for j in jobs}
    rank: dict[str, int] = {}
    for key in reversed(list(TopologicalSorter({j.key: [n for n in j.needs if n in steps] for j in jobs})
                             .static_order())):
        rank[key] = steps[key] + max((rank[c] for c in children[key]), default=0)
    return rank


def run_graph(jobs: Sequence[Job], root: Path, launcher: Launcher, is_done: Callable[[Job], bool] | None = None,
              prepare: Callable[[Job], Job | None] | None = None,
              on_end: Callable[[Job, JobReturn | None], None] | None = None) -> list[JobReturn]:
    """Run the jobs not yet done (``is_done``: its done-file exists under ``root``); the return of
    every job run.

    A failed job of an optional kind (a run, the video) counts as complete for its dependants
    (the video picks a finished run); any other failure leaves its dependants unrun. ``prepare``
    may rewrite a job just before it is submitted, or return None to skip it. ``on_end(job,
    returned)`` is called as each job ends (``returned`` None for a skipped one)."""
    root = Path(root)
    is_done = is_done or (lambda job: job.done(root))
    by_key = {j.key: j for j in jobs}
    order = {j.key: i for i, j in enumerate(jobs)}
    rank = critical_path(jobs)
    graph = TopologicalSorter({j.key: [n for n in j.needs if n in by_key] for j in jobs})
    graph.prepare()
    ready: list[tuple[int, int, str]] = []
    running = 0
    returns: list[JobReturn] = []

    def release() -> None:  # newly ready jobs: the done ones pass straight through, the others queue
        while keys := graph.get_ready():
            for key in keys:
                if is_done(by_key[key]):
                    graph.done(key)
                else:
                    heapq.heappush(ready, (-rank[key], order[key], key))

    release()
    while ready or running:
        while ready and running < launcher.slots:
            job = by_key[heapq.heappop(ready)[2]]
            run = prepare(job) if prepare is not None else job
            if run is None:  # nothing to do
                graph.done(job.key)
                if on_end is not None:
                    on_end(job, None)
                release()
                continue
            launcher.submit(run, root)
            running += 1
        if not running:
            break
        for job, returned in launcher.wait_any():
            running -= 1
            returns.append(returned)
            if not returned.failed or job.kind.optional:
                graph.done(job.key)
            if on_end is not None:
                on_end(job, returned)
        release()
    return returns


class SimulatedLauncher:
    """Simulated time, for planning and tests: a job takes ``seconds(job)``; nothing runs.
    ``now`` is the simulated clock; ``events`` lists (time, "start" | "end", key)."""

    def __init__(self, slots: int, seconds: Callable[[Job], float]):
        self.slots, self.seconds, self.now = slots, seconds, 0.0
        self.events: list[tuple[float, str, str]] = []
        self.heap: list[tuple[float, int, Job]] = []

    def submit(self, job: Job, root: Path) -> None:
        self.events.append((self.now, "start", job.key))
        heapq.heappush(self.heap, (self.now + self.seconds(job), len(self.events), job))

    def end(self, job: Job, root: Path) -> JobReturn:
        """What a job returns when it ends (here: done); a test's launcher may write its files."""
        return JobReturn(job.key, JobStatus.DONE)

    def wait_any(self) -> list[tuple[Job, JobReturn]]:
        end, _, job = heapq.heappop(self.heap)
        self.now = end
        self.events.append((end, "end", job.key))
        return [(job, self.end(job, Path()))]

    def close(self) -> None:
        pass

    def abort(self) -> None:
        self.heap.clear()

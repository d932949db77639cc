"""What a sweep shows while it runs: the env steps done, the jobs done, running and failed, and which stage
is under way ("training actor-critics 12/46"). On a terminal a tqdm bar; elsewhere (CI, a log file) a plain
line now and then, never a ``\\r`` frame."""

from __future__ import annotations

import sys
import time
from collections import Counter
from collections.abc import Sequence
from typing import TextIO

from tqdm import tqdm

from introspect.experiments.sweep.plan import Job, JobKind

PLAIN_EVERY = 60.0  # seconds between two plain progress lines (and one at the end)
STAGES = {  # what a running job of each kind is doing, as the progress says it
    JobKind.BEHAVIOURS: "cloning behaviours",
    JobKind.ACTIVATIONS: "recording activations",
    JobKind.VAE: "training VAEs",
    JobKind.TSNE: "t-SNE",
    JobKind.CHOREOGRAPHER: "training actor-critics",
    JobKind.VIDEO: "rendering the video",
    JobKind.MONITOR: "monitoring episodes",
    JobKind.PREDICT: "experiment 4's tables",
}


class SweepProgress:
    """The sweep's progress on ``stream``: :meth:`started` and :meth:`ended` as jobs run, :meth:`close` at
    the end. ``done_before``: the jobs already finished when this session began."""

    def __init__(self, jobs: Sequence[Job], done_before: Sequence[Job], stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self.jobs, self.total = len(jobs), sum(j.expected_steps for j in jobs)
        self.steps = sum(j.expected_steps for j in done_before)
        self.done, self.failed = len(done_before), 0
        self.of_kind = Counter(j.kind for j in jobs)
        self.done_of_kind = Counter(j.kind for j in done_before)
        self.running: Counter[JobKind] = Counter()
        self.bar: tqdm | None = None
        if self.stream.isatty():
            self.bar = tqdm(total=self.total, initial=self.steps, desc="sweep", unit="step", unit_scale=True,
                            dynamic_ncols=True, file=self.stream)
        self.start = self.last_line = time.monotonic()

    def stage(self) -> str:
        """The stages under way, each with its kind's jobs done of all: ``training actor-critics 12/46``."""
        return ", ".join(f"{STAGES[k]} {self.done_of_kind[k]}/{self.of_kind[k]}"
                         for k in JobKind if self.running[k] > 0)

    def started(self, job: Job) -> None:
        self.running[job.kind] += 1
        self._show()

    def ended(self, job: Job, failed: bool) -> None:
        self.running[job.kind] -= 1
        self.done += 1
        self.done_of_kind[job.kind] += 1
        self.failed += failed
        self.steps += job.expected_steps
        if self.bar is not None:
            self.bar.update(job.expected_steps)
        self._show()

    def line(self) -> str:
        """The plain progress line."""
        share = self.steps / self.total if self.total else 1.0
        minutes = (time.monotonic() - self.start) / 60
        stage = self.stage()
        return (f"sweep: {self.done}/{self.jobs} jobs, {self.failed} failed, {share:.0%} of the env steps, "
                f"{minutes:.0f} min" + (f"; now {stage}" if stage else ""))

    def _show(self) -> None:
        if self.bar is not None:
            stage = self.stage()
            tail = f", {stage}" if stage else ""
            self.bar.set_postfix_str(f"jobs {self.done}/{self.jobs}, failed {self.failed}{tail}")
        elif time.monotonic() - self.last_line >= PLAIN_EVERY:
            self._write_line()

    def _write_line(self) -> None:
        self.stream.write(self.line() + "\n")
        self.stream.flush()
        self.last_line = time.monotonic()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        else:
            self._write_line()

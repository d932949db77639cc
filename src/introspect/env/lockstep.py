"""Many episodes in lockstep (protocol §3): one batched forward answers every episode that waits.

The episodes are the runner's own (:meth:`EpisodeRunner.play`), so a lockstep evaluation plays the same
episodes as one episode at a time; only the forward is batched.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, cast

import numpy as np

from introspect.env.runner import CommandRequest, Decision, Driver, EpisodeResult, EpisodeRunner, Play, Request
from introspect.env.seeds import EpisodeSeed


class LockstepDriver(Protocol):
    """Drives many episodes at once (:func:`run_lockstep`): one call answers every episode that waits
    for a decision, one call every episode that waits for a command, so a policy runs one batched
    forward where a :class:`Driver` would run one per episode."""

    def lane(self, index: int) -> Driver:
        """The driver of lane ``index``: the episode on that lane calls its ``start_episode``,
        ``end_phase`` and ``end_episode`` (and reads its ``gripper``, ``decides_after_timeout``)."""
        ...

    def decide(self, lanes: list[int], requests: list[Decision]) -> None:
        """Each ``lanes[k]`` is at a decision point: ``requests[k]`` is a :class:`Decision`."""
        ...

    def commands(self, lanes: list[int], requests: list[CommandRequest]) -> np.ndarray:
        """Row ``k``: the command of ``lanes[k]`` for ``requests[k]``, a :class:`CommandRequest`."""
        ...


def run_lockstep(runners: Sequence[EpisodeRunner], driver: LockstepDriver,
                 seeds: Sequence[EpisodeSeed]) -> list[EpisodeResult]:
    """Play the episodes of ``seeds`` on the runners' environments in lockstep (lane ``i`` is
    ``runners[i]``; a lane that finishes takes the next episode). Every episode keeps its own seeds,
    phases and time-out; results come in the order of ``seeds``. Deterministic: the same inputs give
    the same batches in the same order."""
    results: list[EpisodeResult | None] = [None] * len(seeds)
    waiting = iter(range(len(seeds)))
    plays: dict[int, tuple[int, Play]] = {}  # lane -> (episode, its play)
    pending: dict[int, Request] = {}  # lane -> what its episode waits for

    def start(lane: int) -> None:
        episode = next(waiting, None)
        if episode is None:
            return
        play = runners[lane].play(driver.lane(lane), seeds[episode])
        plays[lane] = (episode, play)
        advance(lane, None)

    def advance(lane: int, answer: np.ndarray | None) -> None:
        episode, play = plays[lane]
        try:
            pending[lane] = play.send(answer)
        except StopIteration as end:
            results[episode] = end.value
            del plays[lane]
            pending.pop(lane, None)
            start(lane)

    for lane in range(min(len(runners), len(seeds))):
        start(lane)
    while pending:
        lanes = sorted(pending)
        requests = [pending[lane] for lane in lanes]
        deciding = [(lane, r) for lane, r in zip(lanes, requests) if type(r) is Decision]
        if deciding:  # decisions first: a lane's next request after one may be another decision
            lanes = [lane for lane, _ in deciding]
            driver.decide(lanes, [r for _, r in deciding])
            for lane in lanes:
                advance(lane, None)
            continue
        commands = driver.commands(lanes, cast(list[CommandRequest], requests))  # no decision is left
        for k, lane in enumerate(lanes):
            advance(lane, commands[k])
    return results  # type: ignore[return-value]

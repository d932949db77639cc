"""The three prediction tasks on monitored episodes, each from the same inputs with the one classifier of
:mod:`.predict`: will this episode fail (at each decision point and at every step), which noise level
are the senses at, which phase is the robot in. The VAE's reconstruction error and KL are also read as
detectors, with no fitting."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from introspect.env import BEHAVIOURS
from introspect.monitor.config import FAILURE, NOISE, PHASE
from introspect.monitor.predict import AUROC, BALANCED_ACCURACY, Score, cross_validated, detector
from introspect.monitor.records import MonitorProvenance, MonitorRecord
from introspect.records import JSONRecord


def _obs(r: MonitorRecord) -> np.ndarray:
    return r.net_input


def _acts(r: MonitorRecord) -> np.ndarray:
    return r.activations


def _means(r: MonitorRecord) -> np.ndarray:
    return r.state.latent_mean


def _means_logvars(r: MonitorRecord) -> np.ndarray:
    return np.concatenate([r.state.latent_mean, r.state.latent_logvar], axis=1)


def _vae_signals(r: MonitorRecord) -> np.ndarray:
    return np.stack([r.state.recon_error, r.state.kl], axis=1)


# The classifier's inputs, by the name the tables give them (with their widths).
INPUTS: dict[str, Callable[[MonitorRecord], np.ndarray]] = {
    "observation (29)": _obs,
    "activations (256)": _acts,
    "latent means (50)": _means,
    "means + log-variances (100)": _means_logvars,
    "reconstruction error + KL (2)": _vae_signals,
}
# The VAE's own signals read as scores (higher: failure, or noisier), with no classifier.
DETECTORS: dict[str, Callable[[MonitorRecord], np.ndarray]] = {
    "reconstruction error, as a score": lambda r: r.state.recon_error,
    "KL, as a score": lambda r: r.state.kl,
}
# Where the failure is predicted: a decision point (its phase's first input) or every driven step.
POINTS = {"at the start": 0, "after approach": 1, "after grasp": 2, "every step": None}


@dataclass(frozen=True)
class Cell(JSONRecord):
    """One input (row) in one column of a table; ``score`` None where the column cannot be scored."""

    row: str
    column: str
    score: Score | None


@dataclass(frozen=True)
class TaskTable(JSONRecord):
    """One task on one pool of records: which controller, which noise level (None: the levels pooled)."""

    task: str
    metric: str
    controller: str
    noise: float | None
    episodes: int
    failures: int
    rows: list[str]
    columns: list[str]
    cells: list[Cell]
    note: str = ""

    def interval(self) -> str:
        """How its cells' intervals were made, as their scores say ("" when no cell is scored)."""
        return _intervals(c.score for c in self.cells)


@dataclass(frozen=True)
class Pool:
    """Records concatenated: the inputs of each row, its episode (unique across records), its noise level."""

    records: list[MonitorRecord]

    def rows(self, fn: Callable[[MonitorRecord], np.ndarray]) -> np.ndarray:
        return np.concatenate([fn(r) for r in self.records])

    def episode(self) -> np.ndarray:
        offsets = np.cumsum([0] + [r.episodes for r in self.records])
        return np.concatenate([r.episode + o for r, o in zip(self.records, offsets)])

    def failed(self) -> np.ndarray:
        """Per episode (in the pool's numbering): 1 if it failed."""
        return np.concatenate([~r.success for r in self.records]).astype(np.int64)

    def decision_rows(self, decision: int) -> np.ndarray:
        """The pool's rows of one decision point, one per episode that reached it."""
        offsets = np.cumsum([0] + [len(r.phase) for r in self.records])
        rows = [r.decision_rows(decision) for r in self.records]
        return np.concatenate([d[d >= 0] + o for d, o in zip(rows, offsets)])


def failure_table(pool: Pool, controller: str, noise: float | None, n_splits: int, seed: int,
                  permuted: bool) -> TaskTable:
    """AUROC of "this episode will fail" at each point of :data:`POINTS`, per input and per detector."""
    episode, failed = pool.episode(), pool.failed()
    inputs = {name: pool.rows(fn) for name, fn in INPUTS.items()}
    scores = {name: pool.rows(fn) for name, fn in DETECTORS.items()}
    cells, short = [], []
    for column, decision in POINTS.items():
        rows = np.arange(len(episode)) if decision is None else pool.decision_rows(decision)
        y, groups = failed[episode[rows]], episode[rows]
        fewest = min(len(np.unique(groups[y == k])) for k in (0, 1))
        if fewest < n_splits:
            short.append(column)
            cells += [Cell(name, column, None) for name in (*INPUTS, *DETECTORS)]
            continue
        for name, x in inputs.items():
            cells.append(Cell(name, column, cross_validated(x[rows], y, groups, AUROC, n_splits, seed, permuted)))
        for name, s in scores.items():
            cells.append(Cell(name, column, detector(s[rows], y, groups, n_splits, seed)))
    note = (f"not scored {', '.join(short)}: fewer than {n_splits} failing or succeeding episodes reached it"
            if short else "")
    return TaskTable(FAILURE, AUROC, controller, noise, len(failed), int(failed.sum()), [*INPUTS, *DETECTORS],
                     list(POINTS), cells, note)


def too_few(y: np.ndarray, groups: np.ndarray, n_splits: int) -> str:
    """Why a classification of ``y`` cannot be cross-validated on ``n_splits`` folds of whole episodes
    (``groups``): fewer than two classes, or a class in fewer episodes than there are folds; "" if it can."""
    classes = np.unique(y)
    if len(classes) < 2:
        return f"not scored: every row has the one label {classes[0] if len(classes) else '(none)'}"
    fewest = min(len(np.unique(groups[y == k])) for k in classes)
    return f"not scored: a class is in {fewest} episode(s), fewer than the {n_splits} folds" if fewest < n_splits \
        else ""


def noise_table(pool: Pool, controller: str, n_splits: int, seed: int, permuted: bool) -> TaskTable:
    """Balanced accuracy of the noise level (the pool's levels), per input; the detectors' AUROC of each
    noisier level against the lowest."""
    episode = pool.episode()
    levels = np.concatenate([np.full(len(r.phase), r.provenance.noise) for r in pool.records])
    values = sorted(set(levels.tolist()))
    y = np.searchsorted(values, levels)
    column = f"noise level ({len(values)} levels)"
    why = too_few(y, episode, n_splits)
    if why:
        return TaskTable(NOISE, BALANCED_ACCURACY, controller, None, len(np.unique(episode)),
                         int(pool.failed().sum()), [], [], [], why)
    cells = [Cell(name, column, cross_validated(pool.rows(fn), y, episode, BALANCED_ACCURACY, n_splits, seed,
                                                permuted)) for name, fn in INPUTS.items()]
    for k in range(1, len(values)):
        pair = np.isin(y, (0, k))
        for name, fn in DETECTORS.items():
            cells.append(Cell(name, f"{values[k]:.2f} vs {values[0]:.2f} (AUROC)",
                              detector(pool.rows(fn)[pair], (y[pair] == k).astype(np.int64), episode[pair],
                                       n_splits, seed)))
    columns = [column, *[f"{v:.2f} vs {values[0]:.2f} (AUROC)" for v in values[1:]]]
    return TaskTable(NOISE, BALANCED_ACCURACY, controller, None, len(np.unique(episode)), int(pool.failed().sum()),
                     [*INPUTS, *DETECTORS], columns, cells)


def phase_table(pool: Pool, controller: str, noise: float | None, n_splits: int, seed: int,
                permuted: bool) -> TaskTable:
    """Balanced accuracy of the current phase (approach, grasp, retract), per input."""
    episode, y = pool.episode(), pool.rows(lambda r: r.phase)
    column = f"phase ({len(np.unique(y))} of {', '.join(BEHAVIOURS)})"
    why = too_few(y, episode, n_splits)
    if why:
        return TaskTable(PHASE, BALANCED_ACCURACY, controller, noise, len(np.unique(episode)),
                         int(pool.failed().sum()), [], [], [], why)
    cells = [Cell(name, column, cross_validated(pool.rows(fn), y, episode, BALANCED_ACCURACY, n_splits, seed,
                                                permuted)) for name, fn in INPUTS.items()]
    return TaskTable(PHASE, BALANCED_ACCURACY, controller, noise, len(np.unique(episode)), int(pool.failed().sum()),
                     list(INPUTS), [column], cells)


def pools(records: list[MonitorRecord]) -> dict[str, dict[float, list[MonitorRecord]]]:
    """Records by controller, then by noise level (in the order given)."""
    out: dict[str, dict[float, list[MonitorRecord]]] = {}
    for r in records:
        out.setdefault(r.provenance.controller, {}).setdefault(r.provenance.noise, []).append(r)
    return out


def one_vae(records: list[MonitorRecord]) -> bool:
    """Did one VAE read every record? (Two VAEs' latents differ by more than any noise: the noise task
    compares levels under one.)"""
    return len({r.provenance.vae_sha256 for r in records}) == 1


@dataclass(frozen=True)
class StateTables(JSONRecord):
    """What ``predict-state`` writes: every table, the records it read, the cross-validation's settings."""

    tables: list[TaskTable]
    records: list[MonitorProvenance]
    folds: int
    seed: int
    permuted: bool
    classifier: str
    ci: str

    def interval(self) -> str:
        """How the cells' intervals were made, as their scores say (``ci`` when no cell is scored)."""
        return _intervals(c.score for t in self.tables for c in t.cells) or self.ci


def _intervals(scores: Iterable[Score | None]) -> str:
    return "; ".join(dict.fromkeys(s.interval_text for s in scores if s is not None))

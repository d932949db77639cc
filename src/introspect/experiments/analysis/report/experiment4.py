"""The report's experiment 4 (ours, not in the paper): what the monitored episodes' records and the tables of
the three tasks say, as blocks; the sentences that compare inputs are built from the tables' own intervals."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from introspect.experiments.analysis.report.blocks import Block, Figure, Paragraph, Table
from introspect.experiments.analysis.report.figures import EXP4_FIGURE, caption
from introspect.experiments.analysis.summary import Experiment4, MonitoredRecord
from introspect.monitor.predict import Score
from introspect.monitor.tables import METRIC_NAMES, cell_text
from introspect.monitor.tasks import DETECTORS, FAILURE, INPUTS, NOISE, PHASE, StateTables, TaskTable

EVERY_STEP = "every step"  # the failure tables' column the report shows (the others: the tables' own files)
OBSERVATION, ACTIVATIONS, LATENT = list(INPUTS)[:3]


def _short(record: MonitoredRecord) -> str:
    """A controller as the report's columns name it: ``fixed``, ``trained means``, ``brief means``."""
    variant = record.result.provenance.variant
    return record.controller + (f" {variant}" if variant else "")


def _names(exp4: Experiment4) -> dict[str, str]:
    """Each record's controller label (as the tables hold it) -> its short name."""
    return {r.result.provenance.controller: _short(r) for r in exp4.records}


def _tables(exp4: Experiment4, task: str) -> list[TaskTable]:
    return [t for tables in exp4.tables for t in tables.tables if t.task == task]


def _score(table: TaskTable, row: str, column: str) -> Score | None:
    return next((c.score for c in table.cells if c.row == row and c.column == column), None)


def _pool(table: TaskTable, names: dict[str, str]) -> str:
    name = names.get(table.controller, table.controller)
    return name if table.noise is None else f"{name}, noise {table.noise:.2f}"


def _success_table(exp4: Experiment4) -> Table:
    noises = sorted({r.noise for r in exp4.records})
    controllers = list(dict.fromkeys(_short(r) for r in exp4.records))
    cell = {(_short(r), r.noise): f"{r.result.success:.3f} ({r.result.failures} of {r.result.provenance.episodes} "
            "failed)" for r in exp4.records}
    return Table(["controller", *[f"noise {n:.2f}" for n in noises]],
                 [[c, *[cell.get((c, n), "—") for n in noises]] for c in controllers])


def _task_table(tables: Sequence[TaskTable], column: str | None, names: dict[str, str],
                rows: Sequence[str]) -> Table | None:
    """One column of each table (``column`` None: each table's only classifier column), a pool per column."""
    cols = [(t, column or t.columns[0]) for t in tables if t.columns and (column is None or column in t.columns)]
    cols = [(t, c) for t, c in cols if any(_score(t, r, c) is not None for r in rows)]
    if not cols:
        return None
    return Table(["input", *[_pool(t, names) for t, _ in cols]],
                 [[r, *[cell_text(_score(t, r, c)) for t, c in cols]] for r in rows
                  if any(_score(t, r, c) is not None for t, c in cols)])


def compare(tables: Sequence[TaskTable], column: str | None, better: str, than: str) -> str:
    """How ``better`` scores against ``than`` over the pools: in how many its interval lies wholly above,
    wholly below, or overlaps (a sentence; "" when no pool scores both)."""
    above = below = overlap = 0
    for t in tables:
        c = column or (t.columns[0] if t.columns else "")
        a, b = _score(t, better, c), _score(t, than, c)
        if a is None or b is None:
            continue
        if a.ci_low > b.ci_high:
            above += 1
        elif a.ci_high < b.ci_low:
            below += 1
        else:
            overlap += 1
    n = above + below + overlap
    if not n:
        return ""
    return (f"{better} against {than}: higher in {above} of {n} pool(s), lower in {below}, the 95 % intervals "
            f"overlap in {overlap}")


def _noise_detection(tables: Sequence[TaskTable], names: dict[str, str]) -> str:
    """The reconstruction error as a noise detector, its best pairing of levels per controller."""
    out = []
    for t in tables:
        pairs = [(c, _score(t, "reconstruction error, as a score", c)) for c in t.columns[1:]]
        scored = [(c, s) for c, s in pairs if s is not None]
        if scored:
            out.append(f"{names.get(t.controller, t.controller)}: " + ", ".join(
                f"{c.replace(' (AUROC)', '')} {s.mean:.2f} [{s.ci_low:.2f}, {s.ci_high:.2f}]" for c, s in scored))
    return "; ".join(out)


def _notes(tables: Sequence[TaskTable]) -> list[str]:
    """Each task's distinct notes (what was not scored), with how many of its pools they hold for."""
    out = []
    for task in dict.fromkeys(t.task for t in tables):
        mine = [t for t in tables if t.task == task]
        for note in dict.fromkeys(t.note for t in mine if t.note):
            held = sum(t.note == note for t in mine)
            out.append(f"{task}, {held} of {len(mine)} pool(s): {note.removeprefix('not scored').strip(' :')}")
    return out


def _settings(tables: Sequence[StateTables]) -> str:
    if not tables:
        return ""
    t = tables[0]
    return (f"{t.folds} folds grouped by episode (seed {t.seed}); {t.classifier}; interval: {t.interval()}"
            + ("; perm.: the same classifier on labels permuted across episodes" if t.permuted else ""))


def experiment4_items(exp4: Experiment4 | None, figures: Sequence[Path]) -> list[Block]:
    """The section's blocks: the records' success, then each task's table, the comparisons, the figure."""
    if exp4 is None:
        return [Paragraph("Not run in this sweep.")]
    names = _names(exp4)
    items: list[Block] = [Paragraph(
        "Ours, not in the paper: can the robot tell from its own internal state that an episode will fail, "
        "which noise level its senses are at, or which phase it is in? Each controller's monitored episodes "
        "(their own seeds, no training or evaluation episode among them) record at every driven step the "
        "observation, the feature network's activations and the VAE's latent means and log-variances; one "
        "classifier reads each input, cross-validated with whole episodes in each fold. The reconstruction "
        "error and the KL are also read as detectors, with no fitting. Success of the monitored episodes:"),
        _success_table(exp4)]
    if not exp4.tables:
        items.append(Paragraph("No prediction table was made."))
    settings = _settings(exp4.tables)
    failure = _tables(exp4, FAILURE)
    table = _task_table(failure, EVERY_STEP, names, [*INPUTS, *DETECTORS])
    if table is not None:
        found = [s for s in (compare(failure, EVERY_STEP, LATENT, OBSERVATION),
                             compare(failure, EVERY_STEP, LATENT, ACTIVATIONS)) if s]
        items += [Paragraph(f"Will this episode fail? {METRIC_NAMES[failure[0].metric]} at every driven step "
                            f"(failure the positive class; chance 0.50), per controller and noise level "
                            f"(a pool is scored when at least {exp4.tables[0].folds} episodes of each outcome "
                            "reach it; the decision points' columns are in monitor/tables-failure/tables.md)."),
                  table]
        if found:
            items.append(Paragraph("; ".join(found) + "."))
    elif failure:
        items.append(Paragraph("Will this episode fail? Not scored: too few failing or succeeding episodes."))
    noise = _tables(exp4, NOISE)
    table = _task_table(noise, None, names, list(INPUTS))
    if table is not None:
        detection = _noise_detection(noise, names)
        items += [Paragraph(f"Which noise level are the senses at? {METRIC_NAMES[noise[0].metric]} over the "
                            "levels (chance 1 / levels), every record read by the noise-0 VAE (the VAEs of other "
                            "levels have their own latent axes), per controller, its levels pooled."), table]
        if detection:
            items.append(Paragraph(f"The reconstruction error as a noise detector (AUROC, no fitting): {detection}."))
    phase = _tables(exp4, PHASE)
    table = _task_table(phase, None, names, list(INPUTS))
    if table is not None:
        items += [Paragraph(f"Which phase is the robot in? {METRIC_NAMES[phase[0].metric]} over approach, grasp "
                            "and retract (chance 1 / phases)."), table]
    notes = _notes(failure + noise + phase)
    if notes:
        items.append(Paragraph("Not scored: " + "; ".join(notes) + "."))
    if settings:
        items.append(Paragraph(f"Cells: mean over the test folds [{exp4.tables[0].interval()}] (perm.). "
                               f"Cross-validation: {settings}. Each task's full tables: "
                               "monitor/tables-*/tables.md in the sweep folder."))
    items += [Figure(f, caption(f)) for f in figures if f.stem == EXP4_FIGURE]
    return items

"""The prediction tables as Markdown: one table per task and pool of records, a cell per input and column."""

from __future__ import annotations

from introspect.monitor.predict import AUROC, MAX_ITER, Score
from introspect.monitor.tasks import FAILURE, NOISE, StateTables, TaskTable

TITLES = {FAILURE: "Will this episode fail?", NOISE: "Which noise level are the senses at?",
          "phase": "Which phase is the robot in?"}
METRIC_NAMES = {AUROC: "AUROC", "balanced_accuracy": "balanced accuracy"}


def cell_text(score: Score | None) -> str:
    """``mean [low, high]`` and the label-permuted control's mean, or a dash."""
    if score is None:
        return "—"
    text = f"{score.mean:.2f} [{score.ci_low:.2f}, {score.ci_high:.2f}]"
    text += f" (perm. {score.permuted:.2f})" if score.permuted is not None else ""
    return text + ("*" if score.unconverged else "")


def table_heading(table: TaskTable) -> str:
    where = "noise levels pooled" if table.noise is None else f"noise {table.noise:.2f}"
    return (f"{TITLES[table.task]} — {table.controller}, {where}: {table.episodes} episodes, "
            f"{table.failures} failed")


def table_markdown(table: TaskTable) -> str:
    """One table: inputs as rows, the task's columns, the metric and chance beneath."""
    cells = {(c.row, c.column): c.score for c in table.cells}
    if not cells:
        return f"#### {table_heading(table)}\n\n{table.note[0].upper() + table.note[1:]}.\n"
    lines = [f"#### {table_heading(table)}", "", "| input | " + " | ".join(table.columns) + " |",
             "|---|" + "---|" * len(table.columns)]
    rows = [r for r in table.rows if any((r, c) in cells for c in table.columns)]
    for r in rows:
        lines.append(f"| {r} | " + " | ".join(cell_text(cells.get((r, c))) for c in table.columns) + " |")
    scored = [s for s in cells.values() if s is not None]
    chance = sorted({f"{s.chance:.2f}" for s in scored if s.metric == table.metric})
    lines += ["", f"{METRIC_NAMES[table.metric]}: mean over the test folds [{table.interval()}] "
              f"(perm.: the same classifier on labels permuted across episodes); chance {', '.join(chance) or '—'}."]
    if any(s.metric != table.metric for s in scored):
        lines[-1] += " Columns marked AUROC: the score read as it is (chance 0.50)."
    if any(s.unconverged for s in scored):
        lines += ["", f"\\* some of the cell's fits stopped at {MAX_ITER} iterations before converging."]
    if table.note:
        lines += ["", table.note[0].upper() + table.note[1:] + "."]
    return "\n".join(lines) + "\n"


def tables_markdown(tables: StateTables) -> str:
    """Every table, after a line saying what was read and how it was cross-validated."""
    head = [f"Cross-validation: {tables.folds} folds grouped by episode (StratifiedGroupKFold, seed "
            f"{tables.seed}); classifier: {tables.classifier}; interval: {tables.interval()}.", "",
            "Records: " + "; ".join(f"{p.controller} at noise {p.noise:.2f} ({p.episodes} episodes, seed {p.seed}, "
                                    f"VAE {p.vae})" for p in tables.records) + ".", ""]
    return "\n".join(head) + "\n" + "\n".join(table_markdown(t) for t in tables.tables)

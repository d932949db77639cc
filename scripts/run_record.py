"""A finished train-choreographer run's record: what the studies' tables read of it (its config, its curves
and its result; not its checkpoint or TensorBoard folder), and its copy, small enough to carry to another
machine or to commit; and a study carried whole (its runs' records, each row's files, its FE draws). Not a
command: imported by the study scripts beside it."""

from __future__ import annotations

import shutil
from pathlib import Path

RUN_RECORD = ("config.json", "eval.csv", "train.csv", "result.json")


def finished_runs(root: Path) -> list[Path]:
    """The finished runs under ``root`` (``ROW/seed_S`` folders with a result), relative to it, sorted."""
    return sorted(p.parent.relative_to(root) for p in root.glob("*/seed_*/result.json"))


def copy_record(src: Path, dest: Path) -> None:
    """The record of the finished run ``src`` into the new folder ``dest``, made whole beside it and then
    renamed, so a copy cut short leaves no folder that reads as a finished run."""
    _copy_folder(src, dest, RUN_RECORD)


DRAW_FILES = ("behaviours.pt", "behaviours.json", "config.json", "log.csv", "evaluation.json", "diagnostics.json")


def _copy_folder(src: Path, dest: Path, names: tuple[str, ...]) -> None:
    """The files ``names`` of ``src`` that exist into the new folder ``dest``, made whole beside it."""
    part = dest.with_name(dest.name + ".part")
    if part.exists():
        shutil.rmtree(part)  # this function's own leftover from a copy cut short
    part.mkdir(parents=True)
    for name in names:
        if (src / name).exists():
            shutil.copy2(src / name, part / name)
    part.rename(dest)


def carry_study(runs: Path, draws: Path, to_runs: Path, to_draws: Path, row_files: tuple[str, ...],
                draw_marker: str) -> tuple[int, int]:
    """What ``runs`` and ``draws`` hold that ``to_runs`` and ``to_draws`` do not: each finished run's record,
    each row's ``row_files``, and each draw folder that has ``draw_marker`` (its :data:`DRAW_FILES`). Nothing
    already there is overwritten. Returns how many runs and draws were copied."""
    new = [r for r in finished_runs(runs) if not (to_runs / r).exists()]
    for r in new:
        copy_record(runs / r, to_runs / r)
    for name in row_files:
        for done in runs.glob(f"*/{name}"):
            dest = to_runs / done.parent.name / name
            if not dest.exists():
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(done, dest)
    copied = [d.parent for d in sorted(draws.glob(f"seed_*/{draw_marker}")) if not (to_draws / d.parent.name).exists()]
    for folder in copied:
        _copy_folder(folder, to_draws / folder.name, DRAW_FILES)
    return len(new), len(copied)

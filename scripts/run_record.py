"""A finished train-choreographer run's record: what the studies' tables read of it (its config, its curves
and its result; not its checkpoint or TensorBoard folder), and its copy, small enough to carry to another
machine or to commit. Not a command: imported by the study scripts beside it."""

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
    part = dest.with_name(dest.name + ".part")
    if part.exists():
        shutil.rmtree(part)  # this function's own leftover from a copy cut short
    part.mkdir(parents=True)
    for name in RUN_RECORD:
        shutil.copy2(src / name, part / name)
    part.rename(dest)

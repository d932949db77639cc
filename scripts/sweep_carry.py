"""Carry an unfinished sweep's finished work to another machine, small enough to copy or to commit.

    python scripts/sweep_carry.py SWEEP DEST

Copies what ``reproduce`` needs to go on where it stopped (the same command on DEST resumes it):
the preset, the cost records, the cloned behaviours, each VAE and its record, the figures, every
*finished* choreographer run and experiment 4's finished tables. It leaves out what the resumed sweep
makes again or never reads: activation datasets (re-recorded: the VAEs already trained on them are
kept), experiment 4's monitored records (large; remade, the same bytes on the same machine), unfinished runs and
unfinished VAEs (they start over, so no artifact mixes two machines), TensorBoard folders, a finished
VAE's training checkpoint, the locks. Prints what it kept and left out.

DEST must be new or empty, and neither folder may lie inside the other; a sweep that is running (its
lock held) is refused, and is kept from starting while the copy runs. A symbolic link in the sweep is
refused, and no copy is more readable than its source (scripts/safe_copy.py). DEST is filled as a new
folder beside it, renamed to DEST at the end: a failure (a full disk) leaves nothing behind. Errors
are one line: exit 2 for bad input, 1 for the machine.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from introspect.errors import InUseError, UsageError
from introspect.experiments import layout
from introspect.experiments.presets import PRESET_FILE, Preset, preset_from_dict
from introspect.experiments.sweep.plan import ActivationsSpec, MonitorSpec, VAESpec, plan
from introspect.fileio import os_fault
from introspect.introspection.io import vae_outputs
from introspect.locks import LOCK_NAME
from introspect.rundir import RESULT_FILE, TB_DIR
from safe_copy import copy_file, dest_problem, new_folder, read_source, walk
from script_main import run_main

RUN_DEPTH = len(Path(layout.RUNS_GLOB).parts)  # a run folder's depth below the sweep folder
PROG = "sweep_carry.py"


def read_preset(sweep: Path) -> Preset:
    path = sweep / PRESET_FILE
    data, _ = read_source(path)
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError) as exc:
        raise UsageError(f"preset {path} is not valid JSON ({str(exc)[:160]})") from None
    return preset_from_dict(obj, str(path), recorded=True)


@contextlib.contextmanager
def sweep_not_running(sweep: Path) -> Iterator[None]:
    """Refuse a sweep whose lock a live process holds (InUseError, naming it); meanwhile hold the lock
    shared, so no ``reproduce`` starts there while the copy runs. Writes nothing into the sweep."""
    try:
        fd = os.open(sweep / LOCK_NAME, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:  # never locked: no sweep has run there since it was made
        yield
        return
    except OSError as exc:
        raise os_fault(exc, "read the lock of", sweep) from None
    with os.fdopen(fd, "rb") as f:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = f.read(200).decode("utf-8", "replace").strip() or "another process"
            raise InUseError(f"{sweep} is in use by {holder} (a sweep is running there); carry it once that "
                             "has ended") from None
        except OSError as exc:
            raise os_fault(exc, "lock", sweep) from None
        yield


def carry(sweep: Path, dest: Path) -> tuple[int, list[str]]:
    """Copy the finished work of ``sweep`` into the new folder ``dest``; how many files were kept, and
    what was left out."""
    jobs = plan(read_preset(sweep)).jobs  # every FE draw's recordings and VAEs
    activations = {sweep / j.spec.out for j in jobs if isinstance(j.spec, ActivationsSpec)}
    vaes = [sweep / j.spec.out for j in jobs if isinstance(j.spec, VAESpec)]
    vae_files = {f: v for v in vaes for f in vae_outputs(v).by_role().values()}  # each VAE file -> its VAE
    checkpoints = {vae_outputs(v).checkpoint for v in vaes}
    records = {Path(j.output_dir) for j in jobs if isinstance(j.spec, MonitorSpec)}  # large, and remade the same
    brief = Path(layout.BRIEF_RUN)
    kept, left = 0, []
    with sweep_not_running(sweep), new_folder(dest) as stage:
        for src in walk(sweep):
            rel = src.relative_to(sweep)
            record = next((r for r in records if r in rel.parents), None)
            if record is not None:
                left.append(f"{record}/ (a monitored record: remade)")
                continue
            in_run = len(rel.parts) > RUN_DEPTH and Path(*rel.parts[:RUN_DEPTH]).match(layout.RUNS_GLOB)
            if in_run or brief in rel.parents:
                run = Path(*rel.parts[:RUN_DEPTH]) if in_run else brief
                if not os.path.lexists(sweep / run / RESULT_FILE):
                    left.append(f"{run}/ (unfinished)")
                    continue
                if rel.parts[len(run.parts)] == TB_DIR:
                    continue
            if src.name.startswith("."):  # hidden: locks, writes under way
                continue
            if src in activations or src in checkpoints:
                left.append(str(rel))
                continue
            if src in vae_files and not os.path.lexists(vae_files[src]):
                left.append(f"{rel} (unfinished VAE)")
                continue
            copy_file(src, stage / rel)
            kept += 1
    return kept, sorted(set(left))


def check_folders(sweep: Path, dest: Path) -> None:
    """Neither folder inside the other; DEST new or an empty folder (not a link)."""
    try:
        s, d = sweep.resolve(), dest.resolve()
    except (OSError, RuntimeError) as exc:
        raise UsageError(f"cannot resolve {sweep} or {dest}: {exc}") from None
    if d == s:
        raise UsageError(f"DEST {dest} is the sweep folder itself; choose a folder outside it")
    if s in d.parents:
        raise UsageError(f"DEST {dest} is inside the sweep folder {sweep} (the next carry would copy the copy); "
                         "choose a folder outside it")
    if d in s.parents:
        raise UsageError(f"the sweep folder {sweep} is inside DEST {dest}; choose a DEST outside it")
    problem = dest_problem(dest)
    if problem is not None:
        raise UsageError(problem)


def main() -> int:
    if len(sys.argv) != 3:
        raise UsageError("usage: python scripts/sweep_carry.py SWEEP DEST")
    sweep, dest = Path(sys.argv[1]), Path(sys.argv[2])
    if not (sweep / PRESET_FILE).is_file():
        raise UsageError(f"{sweep} holds no sweep (no {PRESET_FILE})")
    check_folders(sweep, dest)
    kept, left = carry(sweep, dest)
    print(f"kept {kept} files; left out: " + (", ".join(left) or "nothing"))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, PROG, "interrupted: nothing was written"))

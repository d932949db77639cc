"""Carry an unfinished sweep's finished work to another machine, small enough to copy or to commit.

    python scripts/sweep_carry.py SWEEP DEST

Copies what ``reproduce`` needs to go on where it stopped (the same command on DEST resumes it):
the preset, the cost records, the cloned behaviours, each VAE and its record, the figures, and every
*finished* choreographer run. It leaves out what the resumed sweep makes again or never reads:
activation datasets (re-recorded: the VAEs already trained on them are kept), unfinished runs and
unfinished VAEs (they start over, so no artifact mixes two machines), TensorBoard folders, a finished
VAE's training checkpoint, the locks. Prints what it kept and left out. DEST must be new or empty.
"""

from __future__ import annotations

import sys
from pathlib import Path

from introspect.experiments import layout
from introspect.experiments.presets import PRESET_FILE, preset_from_dict
from introspect.fileio import atomic_write_bytes, read_json
from introspect.introspection.io import vae_outputs
from introspect.rundir import RESULT_FILE, TB_DIR

RUN_DEPTH = len(Path(layout.RUNS_GLOB).parts)  # a run folder's depth below the sweep folder


def carry(sweep: Path, dest: Path) -> tuple[int, list[str]]:
    preset = preset_from_dict(read_json(sweep / PRESET_FILE, "preset"), str(sweep / PRESET_FILE))
    levels = preset.noise_levels()
    activations = {sweep / layout.activations_file(n) for n in levels}
    vae_files = {f: sweep / layout.vae_file(n) for n in levels
                 for f in vae_outputs(sweep / layout.vae_file(n)).values()}  # each VAE file -> its VAE
    checkpoints = {vae_outputs(v)["checkpoint"] for v in vae_files.values()}
    kept, left = 0, []
    for src in sorted(sweep.rglob("*")):
        if src.is_dir():
            continue
        rel = src.relative_to(sweep)
        if len(rel.parts) > RUN_DEPTH and Path(*rel.parts[:RUN_DEPTH]).match(layout.RUNS_GLOB):
            run = Path(*rel.parts[:RUN_DEPTH])
            if not (sweep / run / RESULT_FILE).exists():
                left.append(f"{run}/ (unfinished)")
                continue
            if rel.parts[RUN_DEPTH] == TB_DIR:
                continue
        if src.name.startswith("."):  # hidden: locks, writes under way
            continue
        if src in activations or src in checkpoints:
            left.append(str(rel))
            continue
        if src in vae_files and not vae_files[src].exists():
            left.append(f"{rel} (unfinished VAE)")
            continue
        atomic_write_bytes(dest / rel, src.read_bytes())
        kept += 1
    return kept, sorted(set(left))


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: python scripts/sweep_carry.py SWEEP DEST", file=sys.stderr)
        return 2
    sweep, dest = Path(sys.argv[1]), Path(sys.argv[2])
    if not (sweep / PRESET_FILE).is_file():
        print(f"error: {sweep} holds no sweep (no {PRESET_FILE})", file=sys.stderr)
        return 2
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        print(f"error: {dest} exists and is not an empty folder", file=sys.stderr)
        return 2
    kept, left = carry(sweep, dest)
    print(f"kept {kept} files; left out: " + (", ".join(left) or "nothing"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Carry an unfinished sweep's finished work to another machine or session, small enough to commit.

    python scripts/sweep_carry.py SWEEP DEST

Copies what ``reproduce`` needs to go on where it stopped (the same command on DEST resumes it):
the preset, the cost records, the cloned behaviours, each VAE and its record, the figures, and every
*finished* choreographer run. It leaves out what the resumed sweep makes again or never reads:
activation datasets (re-recorded: the VAEs already trained on them are kept), unfinished runs and
unfinished VAEs (they start over, so no artifact mixes two machines), TensorBoard folders, a finished
VAE's training checkpoint, the locks. Prints what it kept and left out.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

LEFT_OUT_NAMES = {"activations.npz", "vae.ckpt"}
RUNS = "runs"


def _finished_run(path: Path) -> bool:
    return (path / "result.json").exists()


def carry(sweep: Path, dest: Path) -> tuple[int, list[str]]:
    kept, left = 0, []
    for src in sorted(sweep.rglob("*")):
        rel = src.relative_to(sweep)
        if src.is_dir():
            continue
        parts = rel.parts
        if parts[0] == RUNS and len(parts) >= 5:
            run = sweep.joinpath(*parts[:5])
            if not _finished_run(run):
                left.append(f"{Path(*parts[:5])}/ (unfinished)")
                continue
            if len(parts) > 5 and parts[5] == "tb":
                continue
        if src.name in LEFT_OUT_NAMES or src.name.startswith("."):
            left.append(str(rel))
            continue
        if parts[0] == "introspection" and src.name.startswith("vae.") and not (src.parent / "vae.pt").exists():
            left.append(f"{rel} (unfinished VAE)")
            continue
        out = dest / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, out)
        kept += 1
    return kept, sorted(set(left))


def main() -> int:
    if len(sys.argv) != 3 or not Path(sys.argv[1], "preset.json").is_file():
        print(__doc__, file=sys.stderr)
        return 2
    dest = Path(sys.argv[2])
    if dest.exists() and any(dest.iterdir()):
        print(f"{dest} is not empty", file=sys.stderr)
        return 2
    kept, left = carry(Path(sys.argv[1]), dest)
    print(f"kept {kept} files; left out: " + (", ".join(left) or "nothing"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

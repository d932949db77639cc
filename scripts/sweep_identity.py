"""Is a refactor artifact-neutral? Run a reduced sweep with the code under test, or compare two sweeps.

    python scripts/sweep_identity.py run smoke OUT          # the smoke preset
    python scripts/sweep_identity.py run reduced OUT        # quick, cut down (see REDUCED)
    python scripts/sweep_identity.py compare BEFORE AFTER

``compare`` checks that every ``.csv``, ``.npz`` and ``.pt`` file is byte-identical (the same set of
files on both sides) and that ``summary.json`` is equal apart from its cost and machine records (each read
as this version's record, so a summary of an older schema compares by its numbers, not its spelling).
Exit status 0 when identical, 1 with one line per difference otherwise.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from introspect.errors import UsageError
from introspect.experiments.analysis.summary import SweepSummary
from script_main import run_main  # scripts/script_main.py, beside this script

ARTIFACTS = (".csv", ".npz", ".pt")
SUMMARY_VOLATILE = ("sweep_cost", "machine", "software")  # what a rerun may change: time, machine, commit
# quick, cut down to minutes: 2 seeds x 200 episodes in experiment 2, 1 seed x 200 per noise level in experiment 3
REDUCED = {"preset": "quick", "seeds": 2, "episodes": 200, "overrides": {"exp3_seeds": 1, "exp3_episodes": 200}}


def run(which: str, out: str) -> None:
    from introspect.experiments.jobs import SweepConfig, reproduce

    config = SweepConfig(preset="smoke", workers=1) if which == "smoke" else SweepConfig(workers=1, **REDUCED)
    print(json.dumps(reproduce(config, out, progress=False).to_json()))


def _summary(root: Path) -> dict:
    data = SweepSummary.from_json(json.loads((root / "summary.json").read_text())).to_json()
    return {k: v for k, v in data.items() if k not in SUMMARY_VOLATILE}


def compare(before: Path, after: Path) -> list[str]:
    problems = []
    files = {side: {p.relative_to(side) for p in side.rglob("*") if p.suffix in ARTIFACTS} for side in (before, after)}
    for rel in sorted(files[before] ^ files[after]):
        problems.append(f"{rel}: only in {before if rel in files[before] else after}")
    for rel in sorted(files[before] & files[after]):
        if (before / rel).read_bytes() != (after / rel).read_bytes():
            problems.append(f"{rel}: bytes differ")
    a, b = _summary(before), _summary(after)
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            problems.append(f"summary.json: {key} differs")
    return problems


def main() -> int:
    if len(sys.argv) == 4 and sys.argv[1] == "run" and sys.argv[2] in ("smoke", "reduced"):
        run(sys.argv[2], sys.argv[3])
        return 0
    if len(sys.argv) == 4 and sys.argv[1] == "compare":
        problems = compare(Path(sys.argv[2]), Path(sys.argv[3]))
        print("\n".join(problems) or "identical: every .csv, .npz and .pt byte for byte; summary.json apart from "
              + " and ".join(SUMMARY_VOLATILE))
        return 1 if problems else 0
    raise UsageError("usage: sweep_identity.py run smoke|reduced OUT, or compare BEFORE AFTER (see its docstring)")


if __name__ == "__main__":
    sys.exit(run_main(main))

"""Feature-network draws: clone the behaviours again with other seeds and schedules, and diagnose each FE.

One trained FE is one draw. This script clones more of them with the real CLI and runs
``introspect fe-diagnostics`` on each (and on the shipped behaviours), so that a BBRL study can vary
the FE as well as the actor-critic's seed.

    python scripts/fe_draws.py run [--workers 2]    # clone every draw not yet finished, then diagnose it
    python scripts/fe_draws.py table                # the draws' diagnostics as a Markdown table

The draws, in ``runs/fe-draws/<name>`` (a cloning run folder: resumed by the same command):

- ``seed_1`` ... ``seed_6``: ``introspect train-behaviours --seed S`` on the reference schedule
  (2 500 / 2 000 / 3 000 episodes);
- ``approach_10000``: seed 0 (the shipped behaviours' seed), approach continued to 10 000 episodes;
- ``converged``: seed 0, approach stopped at the first checkpoint episode E (a multiple of 50, as the
  authors saved every 50) of ``approach_10000``'s log at which :func:`converged_at` holds: the last 100
  episodes succeed at least 95 % of the time (the learner drives the approach, the expert the rest) and
  the mean loss of the last 250 episodes is at most 5 % below that of the 250 before (a plateau).
  Seed 0's first E approach episodes are the same in both runs, so this is the same FE trajectory
  stopped at E.

A draw is valid for the study only if its fixed-order success (``fixed_order_success``, 200 episodes,
seed 123, noise 0) is at least 0.95.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from script_main import Parser, run_main  # scripts/script_main.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs" / "fe-draws"
SHIPPED = ROOT / "src" / "introspect" / "behaviours" / "weights" / "noise_0.00"
SCHEDULE = (2500, 2000, 3000)
LONG_APPROACH = 10_000
DIAGNOSTICS = "diagnostics.json"
VALID_SUCCESS = 0.95
# converged_at's criterion
WINDOW_SUCCESS, MIN_SUCCESS, WINDOW_LOSS, PLATEAU, EVERY = 100, 0.95, 250, 0.05, 50
LONG_DONE = threading.Event()  # approach_10000 has ended (the converged draw reads its log)


@dataclass(frozen=True)
class Draw:
    name: str
    seed: int
    episodes: tuple[int, int, int]

    @property
    def folder(self) -> Path:
        return RUNS / self.name

    def clone_command(self) -> list[str]:
        return ["introspect", "train-behaviours", "--out", str(self.folder), "--seed", str(self.seed),
                "--episodes", *map(str, self.episodes), "--json"]




def converged_at(log_csv: Path) -> int | None:
    """The first approach episode E (a multiple of ``EVERY``) at which the last ``WINDOW_SUCCESS`` episodes
    succeed ≥ ``MIN_SUCCESS`` of the time and the last ``WINDOW_LOSS`` episodes' mean loss is at most
    ``PLATEAU`` below the ``WINDOW_LOSS`` before; None if the log never gets there."""
    with open(log_csv, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["stage"] == "approach"]
    loss = [float(r["loss"]) for r in rows]
    success = [int(r["success"]) for r in rows]
    for e in range(2 * WINDOW_LOSS, len(rows) + 1, EVERY):
        recent = success[e - WINDOW_SUCCESS:e]
        last, before = loss[e - WINDOW_LOSS:e], loss[e - 2 * WINDOW_LOSS:e - WINDOW_LOSS]
        mean_last, mean_before = sum(last) / len(last), sum(before) / len(before)
        if sum(recent) / len(recent) >= MIN_SUCCESS and mean_last >= (1 - PLATEAU) * mean_before:
            return e
    return None


def draws() -> list[Draw]:
    out = [Draw("approach_10000", 0, (LONG_APPROACH, *SCHEDULE[1:]))]
    out += [Draw(f"seed_{s}", s, SCHEDULE) for s in range(1, 7)]
    return out


def _exe() -> str:
    return str(Path(sys.executable).parent / "introspect")


def _run(cmd: list[str], log: Path) -> int:
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as f:
        return subprocess.run([_exe(), *cmd[1:]], stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode


def diagnose(name: str, behaviours: Path) -> int:
    out = RUNS / name / DIAGNOSTICS
    if out.exists():
        return 0
    tmp = out.with_suffix(".json.tmp")
    out.parent.mkdir(parents=True, exist_ok=True)
    where = behaviours.relative_to(ROOT) if behaviours.is_relative_to(ROOT) else behaviours  # no machine path
    r = subprocess.run([_exe(), "fe-diagnostics", "--behaviours", str(where), "--sequence-episodes", "20",
                        "--json"], capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        print(f"{name}: fe-diagnostics failed: {r.stderr.strip()}", file=sys.stderr)
        return r.returncode
    tmp.write_text(r.stdout.strip().splitlines()[-1] + "\n")
    os.replace(tmp, out)
    return 0


def clone_and_diagnose(draw: Draw) -> str:
    if not (draw.folder / "behaviours.pt").exists():
        rc = _run(draw.clone_command(), RUNS / "logs" / f"{draw.name}.log")
        if rc != 0:
            return f"{draw.name}: train-behaviours exited {rc} (see runs/fe-draws/logs/{draw.name}.log)"
    rc = diagnose(draw.name, draw.folder)
    return f"{draw.name}: {'done' if rc == 0 else f'fe-diagnostics exited {rc}'}"


def converged_draw() -> str:
    """Clone the converged draw, once ``approach_10000`` has finished (it is the first job, so by the time
    a worker reaches this one it has long been running)."""
    LONG_DONE.wait()
    done = RUNS / "approach_10000" / "behaviours.pt"
    log = RUNS / "approach_10000" / "log.csv"
    e = converged_at(log) if done.exists() else None
    if e is None:
        return "converged: approach_10000 did not finish, or never met the criterion"
    return clone_and_diagnose(Draw("converged", 0, (e, *SCHEDULE[1:])))


def run(workers: int) -> None:
    print(f"shipped: {'done' if diagnose('shipped', SHIPPED) == 0 else 'fe-diagnostics failed'}", flush=True)
    def job(d: Draw) -> str:
        try:
            return clone_and_diagnose(d)
        finally:
            if d.name == "approach_10000":
                LONG_DONE.set()

    jobs = [lambda d=d: job(d) for d in draws()] + [converged_draw]
    with ThreadPoolExecutor(workers) as pool:
        for line in pool.map(lambda job: job(), jobs):
            print(line, flush=True)


def table(folder: Callable[[str], Path] | None = None) -> str:
    """The draws' table, each draw read from ``folder(name)`` (default: this machine's ``runs/fe-draws``)."""
    where = folder or (lambda name: RUNS / name)
    rows = ["| draw | cloning | fixed-order success | valid | fc2 std per dim | mean abs fc2 | offset | "
            "approach - grasp (std units) | grasp - retract (std units) | greedy variability raw / centred / "
            "standardised | sequences that solve the task |", "|" + "---|" * 11]
    names = ["shipped"] + [d.name for d in draws()] + ["converged"]
    for name in names:
        f = where(name) / DIAGNOSTICS
        if not f.exists():
            continue
        d = json.loads(f.read_text())
        cfg = SHIPPED / "config.json" if name == "shipped" else where(name) / "config.json"
        c = json.loads(cfg.read_text()) if cfg.exists() else {}
        cloning = f"seed {c.get('seed', '?')}, {' / '.join(map(str, c.get('episodes', [])))}"
        g, s = d["greedy_variability"], d["fixed_order_success"]
        seqs = ", ".join(f"{k} ({v:.2f})" for k, v in (d.get("sequences_succeeding") or {}).items())
        rows.append(f"| {name} | {cloning} | {s:.3f} | {'yes' if s >= VALID_SUCCESS else 'no'} | "
                    f"{d['fc2_std_per_dim']:.3f} | {d['fc2_mean_abs']:.3f} | {d['fc2_offset']:.3f} | "
                    f"{d['contrast']['approach-grasp']:.3f} ({d['contrast_standardised']['approach-grasp']:.2f}) | "
                    f"{d['contrast']['grasp-retract']:.3f} ({d['contrast_standardised']['grasp-retract']:.2f}) | "
                    f"{g['raw']:.2f} / {g['centred']:.2f} / {g['standardised']:.2f} | {seqs} |")
    return "\n".join(rows) + "\n"


def main() -> None:
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--workers", type=int, default=2)
    sub.add_parser("table")
    a = p.parse_args()
    if a.cmd == "run":
        if a.workers < 1:
            p.error("--workers must be positive")
        run(a.workers)
    else:
        print(table(), end="")


if __name__ == "__main__":
    sys.exit(run_main(main))

"""The BBRL baseline study: rows of 10 seeds x 2 000 episodes, and docs/baseline.md.

Each row is one `introspect train-choreographer` command line per seed (the real CLI, so the
table's commands are exactly what ran). Runs go to ``runs/baseline/<row>/seed_<s>`` and resume
with the same command (the run folder contract); finished runs are skipped.

    python scripts/baseline_study.py run a b c      # runs rows a, b, c on a pool of 2 processes
    python scripts/baseline_study.py table          # docs/baseline.md from whatever rows are finished
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from doc_section import write_section  # scripts/doc_section.py, beside this script
from script_main import Failed, Parser, run_main  # scripts/script_main.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs" / "baseline"
DOC = ROOT / "docs" / "baseline.md"
SEEDS = range(10)
EPISODES, EVAL_EVERY, EVAL_EPISODES = 2000, 100, 20


@dataclass(frozen=True)
class Row:
    name: str
    what: str  # what the row changes, in words
    args: tuple[str, ...] = ()  # extra train-choreographer flags
    tests: str = ""  # the cause this row tests
    variant: str = "bbrl"
    needs: tuple[str, ...] = field(default=())  # files that must exist first

    def command(self, seed: int, out: Path | str) -> list[str]:
        return ["introspect", "train-choreographer", "--variant", self.variant, "--episodes", str(EPISODES),
                "--eval-every", str(EVAL_EVERY), "--eval-episodes", str(EVAL_EPISODES), "--seed", str(seed),
                *self.args, "--out", str(out)]


B_OLD = "docs/baseline/behaviours-default-init"  # the package's earlier behaviours (PyTorch-default FE init)
B_REF = "runs/baseline/behaviours-ref"  # re-cloned: Xavier FE init, per-dimension retract steps, unclipped approach
B_HOVER = "runs/baseline/behaviours-hover"  # as B_REF, and the FE reads rel z + 0.03 in the approach phase
V_REF = "runs/baseline/vae-ref/vae.pt"  # recorded and trained on B_REF as quick does (300 episodes, 50 epochs)
OURS = ("--phase-commands", "ours")

ROWS = {r.name: r for r in [
    Row("a", "the package's earlier behaviours (PyTorch-default FE init), our phase commands",
        ("--behaviours", B_OLD, *OURS), "the starting point"),
    Row("b", "re-cloned behaviours (reference: Xavier-normal FE, unclipped approach targets, per-dimension "
        "retract steps), our phase commands", ("--behaviours", B_REF, *OURS), "the FE's init and cloning"),
    Row("c", "(b) with the reference's phase commands (grasp gripper -0.01, yaw from the grasp head in the "
        "grasp phase only)", ("--behaviours", B_REF), "the phase commands"),
    Row("d1.5", "(c), actor-critic reads 1.5 * fc2 (diagnostic)", ("--behaviours", B_REF, "--fc2-gain", "1.5"),
        "input scale"),
    Row("d3", "(c), actor-critic reads 3 * fc2 (diagnostic)", ("--behaviours", B_REF, "--fc2-gain", "3"),
        "input scale"),
    Row("d10", "(c), actor-critic reads 10 * fc2 (diagnostic)", ("--behaviours", B_REF, "--fc2-gain", "10"),
        "input scale"),
    Row("dc", "(c), actor-critic reads fc2 - mean (centred only; diagnostic)",
        ("--behaviours", B_REF, "--fc2-centre", "--vae", V_REF), "input offset"),
    Row("e", "(c) on behaviours cloned with the reference's approach input (rel z + 0.03 in the approach phase, "
        "in cloning and in the choreographer's episodes)", ("--behaviours", B_HOVER), "the hover offset"),
    Row("f", "bbrl_scaled (fc2 standardised) on the behaviours of (c)",
        ("--behaviours", B_REF, "--vae", V_REF), "the learner itself", variant="bbrl_scaled"),
]}


def run_rows(names: list[str], workers: int) -> None:
    jobs = [(ROWS[n], s) for n in names for s in SEEDS]
    exe = Path(sys.executable).parent / "introspect"

    def one(job: tuple[Row, int]) -> tuple[str, int, int]:
        row, seed = job
        out = RUNS / row.name / f"seed_{seed}"
        if (out / "result.json").exists():
            return row.name, seed, 0
        out.parent.mkdir(parents=True, exist_ok=True)
        cmd = row.command(seed, out)
        cmd[0] = str(exe)
        with open(out.parent / f"seed_{seed}.log", "w") as log:
            rc = subprocess.call(cmd + ["--json"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        print(f"{row.name} seed {seed}: exit {rc}", flush=True)
        return row.name, seed, rc

    with ThreadPoolExecutor(workers) as pool:
        results = list(pool.map(one, jobs))
    failed = [r for r in results if r[2] != 0]
    if failed:
        raise Failed(f"{failed}")


def table() -> None:
    sys.path.insert(0, str(ROOT / "src"))
    from introspect.experiments.analysis.results import load_run
    from introspect.experiments.analysis.stats import LOCK_RULE
    from introspect.experiments.analysis.summarize import summarize_group

    lines = ["# The BBRL baseline study", "",
             f"Each row: 10 seeds (0-9) x {EPISODES} training episodes, a greedy evaluation of "
             f"{EVAL_EPISODES} episodes every {EVAL_EVERY} (the fixed evaluation seeds). Made by "
             "`python scripts/baseline_study.py run ROW` and `... table` on a 2-core Intel Xeon VM.", "",
             f"Locked: {LOCK_RULE}.", "",
             TABLE_HEADER + " locked seeds (sequence) | "
             "mean curve reaches 80 % at | mean success over training | final success | "
             "mean state values (approach / grasp / retract) |",
             "|---|---|---|---|---|---|---|---|"]
    commands = []
    for row in ROWS.values():
        dirs = [RUNS / row.name / f"seed_{s}" for s in SEEDS]
        if not all((d / "result.json").exists() for d in dirs):
            continue
        g, _ = summarize_group([load_run(d) for d in dirs], n_resamples=2000)
        per = g.seed_outcomes.per_seed
        reached = [(s, o.episodes_to_threshold) for s, o in zip(SEEDS, per) if o.reached]
        locked = [(s, o.tail_sequence) for s, o in zip(SEEDS, per) if o.locked]
        reach_txt = f"{len(reached)}/10" + (": " + ", ".join(f"s{s} {e}" for s, e in reached) if reached else "")
        lock_txt = f"{len(locked)}/10" + (": " + ", ".join(f"s{s} {q}" for s, q in locked) if locked else "")
        ms, fs = g.mean_success, g.final_success
        vals = " / ".join(f"{g.state_values[k].mean:+.2f}" for k in ("approach", "grasp", "retract"))
        e80 = g.episodes_to_threshold
        lines.append(f"| {row.name} | {row.what} | {reach_txt} | {lock_txt} | {e80 or 'never'} | {ms.mean:.2f} "
                     f"[{ms.ci[0]:.2f}, {ms.ci[1]:.2f}] | {fs.mean:.2f} [{fs.ci[0]:.2f}, "
                     f"{fs.ci[1]:.2f}] | {vals} |")
        command = " ".join(row.command(0, f"runs/baseline/{row.name}/seed_0"))
        commands.append(f"- **{row.name}** ({row.tests}): `{command}` "
                        "(seeds 0-9)")
    lines += ["", "Brackets: 95 % bootstrap confidence intervals over the seeds.", "", *contrast_table(), "",
              "## Commands", "", "The inputs:", "", *SETUP, "", "The rows:", "", *commands]
    write_section(DOC, START, END, lines, TABLE_HEADER)  # keeps the hand-written text around it
    print(DOC)


SETUP = [
    f"- `{B_REF}` (the shipped behaviours, the same file as "
    "`src/introspect/behaviours/weights/noise_0.00/behaviours.pt`): "
    f"`introspect train-behaviours --out {B_REF}` (defaults: seed 0, 2 500 / 2 000 / 3 000 episodes, Xavier-normal FE, "
    "unclipped targets, per-dimension retract steps, the true approach input)",
    f"- `{B_HOVER}`: `introspect train-behaviours --out {B_HOVER} --approach-input hover`",
    f"- `{B_OLD}`: the package's earlier behaviours (PyTorch-default FE init, clipped targets, one retract "
    "step per env step, retract continued for 6 000 more episodes), kept for row a",
    f"- `{V_REF}`: `introspect collect-activations --behaviours {B_REF} --out runs/baseline/vae-ref/acts.npz "
    "--episodes 300` then `introspect train-vae --data runs/baseline/vae-ref/acts.npz --out "
    f"{V_REF} --epochs 50` (quick's sizes; 12 of 50 active units, R² 0.99)",
]
START, END = "<!-- baseline_study.py table: start -->", "<!-- baseline_study.py table: end -->"
TABLE_HEADER = "| row | what | seeds reaching 80 % (first evaluation ≥ 80 %) |"  # never rewritten with fewer rows
CONTRASTS = {"a": "contrast-old.json", "b, c, d, f": "contrast-ref.json", "e": "contrast-hover.json"}


def contrast_table() -> list[str]:
    """The FE's decision contrasts and the fixed sequences that solve the task (scripts/fe_contrast.py)."""
    rows = []
    for used_by, name in CONTRASTS.items():
        path = RUNS / name
        if not path.exists():
            continue
        d = json.loads(path.read_text())
        solve = ", ".join(f"{k} ({v:.2f})" for k, v in sorted(d["sequence_success"].items(), key=lambda kv: -kv[1])
                          if v >= 0.5)
        c, z = d["contrast"], d["contrast_standardised"]
        rows.append(f"| {used_by} | `{d['behaviours']}` | {d['fc2_std_per_dim']:.3f} | {c['approach-grasp']:.3f} "
                    f"({z['approach-grasp']:.2f}) | {c['grasp-retract']:.3f} ({z['grasp-retract']:.2f}) | {solve} |")
    if not rows:
        return []
    return ["What BBRL reads and what it must find (`python scripts/fe_contrast.py B --sequence-episodes 20`; "
            "fc2 on 20 expert episodes, seed 123; mean |difference| per dimension of the mean fc2 at two decision "
            "points, raw and in units of each dimension's std; the fixed behaviour sequences, under the rows' "
            "phase commands, that succeed in at least half of 20 episodes):", "",
            "| rows | behaviours | fc2 std per dim | approach - grasp | grasp - retract | "
            "sequences that solve the task |",
            "|---|---|---|---|---|---|", *rows]


def main() -> None:
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("rows", nargs="+", choices=list(ROWS))
    r.add_argument("--workers", type=int, default=2)
    sub.add_parser("table")
    a = p.parse_args()
    if a.cmd == "run":
        run_rows(a.rows, a.workers)
    else:
        table()


if __name__ == "__main__":
    sys.exit(run_main(main))

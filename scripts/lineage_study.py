"""BBRL on the authors' lineage environment (a fixed goal, a one-sided block yaw; protocol §2), measured the
way the authors measured it: the fraction of runs that have learned by episode x (docs/baseline.md).

    python scripts/lineage_study.py clone 0 1 2      # lineage FE draws: cloned on that env, evaluated, diagnosed
    python scripts/lineage_study.py run g a b c cg   # rows (20 seeds each), seed-major, 2 workers
    python scripts/lineage_study.py table --commit C  # docs/baseline.md's section (C: the runs' commits)
    python scripts/lineage_study.py carry            # finished runs into carry/lineage, to go on elsewhere

Rows, each 20 seeds x 2 000 episodes with a greedy evaluation of 20 episodes every 100 (as the FE study):

- ``g``: the shipped FE in Gymnasium's environment (the reference point, on the same MuJoCo);
- ``a``: the shipped FE in the lineage environment, not re-cloned (``--cross-env``);
- ``b``: the lineage draw with the highest fixed-order success;
- ``c``: the lineage draw whose fixed-order success is nearest the authors' ~0.85, if one is within 0.05 of it;
  else ``docs/baseline/fe-draws/seed_4`` (cloned on Gymnasium's env, 0.835 there), played on the lineage env;
- ``cg``: c's behaviours in Gymnasium's environment, c's control: a draw and an env are told apart.

Every command is the real CLI. Runs go to ``runs/lineage/<row>/seed_<s>`` and draws to
``runs/lineage-draws/seed_<d>``; both resume with the same command, and finished ones are skipped.
A study too long for one session goes on elsewhere: ``carry`` copies each finished run's record (config,
curves, result) and each row's fixed-order evaluation into ``carry/lineage``, and each evaluated draw into
``docs/baseline/lineage-draws`` (kept for good); ``run`` and ``table`` first copy back what those hold
that ``runs/`` does not. A folder already there is never overwritten.
"""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import mujoco
import numpy as np
from scipy import stats

from doc_section import check_commit, median_time_to_learn, write_section
from introspect.errors import UsageError
from introspect.experiments.analysis.aggregate import logrank_p, time_to_learn
from introspect.experiments.analysis.results import load_run
from introspect.experiments.analysis.stats import block_means, episodes_to_reach
from run_record import carry_study, finished_runs  # scripts/run_record.py, beside this script
from script_main import Failed, Parser, run_main

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs" / "lineage"
CARRIED = ROOT / "carry" / "lineage"
CARRIED_DRAWS = ROOT / "docs" / "baseline" / "lineage-draws"  # the draws are kept: rows b and c read them
DRAWS = ROOT / "runs" / "lineage-draws"
SHIPPED = ROOT / "src" / "introspect" / "behaviours" / "weights" / "noise_0.00"
SEEDS = range(20)
EPISODES, EVAL_EVERY, EVAL_EPISODES = 2000, 100, 20
LINEAGE = ("--goal", "fixed", "--block-yaw", "one_sided")
CLONING = ("--grasp-gripper", "reference")  # the draws: the reference schedule with its per-stage gripper commands
FIXED_ORDER_EPISODES = 200  # the draws' fixed-order evaluation (evaluate-behaviours, seed 123)
AUTHORS_CEILING = 0.85  # the fixed-order success the authors' behaviours had, about (read off their figures)
NEAR = 0.05  # row c: a lineage draw this close to AUTHORS_CEILING, else FALLBACK
FALLBACK = ROOT / "docs" / "baseline" / "fe-draws" / "seed_4"  # a Gymnasium-env draw at 0.835 fixed-order success
EVALUATION = "evaluation.json"  # a draw's fixed-order success on its env, beside its behaviours
FIXED_ORDER = "fixed_order.json"  # a row's behaviours' fixed-order success on the row's env, in the row's folder
THRESHOLD = 0.8
VALID = 0.95  # a draw whose fixed-order success is below this is not a valid FE (as the FE study's rule)
DOC = ROOT / "docs" / "baseline.md"
CARRY = ROOT / "docs" / "baseline" / "lineage"
START, END = "<!-- lineage_study.py table: start -->", "<!-- lineage_study.py table: end -->"
TABLE_HEADER = "| row | what | behaviours (fixed-order success) |"  # never rewritten with fewer rows
# The authors' BBRL, read by eye off their figures (approximate): batch, what, runs learned of runs, block
# success at 1 000 / 2 000 (A ends at 0.83 +- 0.05; B, on longer-trained behaviours, at 0.82 +- 0.29 by 5 000)
AUTHORS = (("A", "10 runs × 2 000 episodes (`images/bbrl_success.png`)", 10, 10, 0.57, 0.83),
           ("B", "10 runs × 5 000 episodes (`images/bbrl.png`), learned by 5 000", 9, 10, 0.60, 0.72))


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


@dataclass(frozen=True)
class Row:
    name: str
    what: str
    env: tuple[str, ...]  # the train-choreographer flags of its environment
    picks: str = ""  # whose behaviours it plays: that row's rule ("": its own)
    against: tuple[str, ...] = ("g",)  # the rows it is tested against, beside the authors' batches
    label: str = ""  # how a row tested against it is told what it is

    def behaviours(self) -> Path | None:
        """The behaviours folder, or None while the draws that pick it are not evaluated."""
        rule = self.picks or self.name
        if rule in ("g", "a"):
            return SHIPPED
        scores = draw_scores()
        if not scores:
            return None
        if rule == "b":
            return DRAWS / max(scores, key=lambda d: (scores[d], d))
        near = min(scores, key=lambda d: (abs(scores[d] - AUTHORS_CEILING), d))
        return DRAWS / near if abs(scores[near] - AUTHORS_CEILING) <= NEAR else FALLBACK

    def flags(self) -> tuple[str, ...]:
        """The env's flags, and ``--cross-env`` for behaviours cloned on another env (draws: the lineage env)."""
        beh = self.behaviours()
        cloned_on_lineage = beh is not None and beh.is_relative_to(DRAWS)
        return (*self.env, "--cross-env") if cloned_on_lineage != bool(self.env) else self.env

    def description(self) -> str:
        if self.name == "c" and self.behaviours() == FALLBACK:
            return (f"no lineage draw within {NEAR} of {AUTHORS_CEILING}: `{FALLBACK.name}` (cloned on Gymnasium's "
                    "env, fixed-order success 0.835 there), lineage environment")
        return self.what

    def command(self, seed: int) -> list[str]:
        beh = self.behaviours()
        assert beh is not None, f"row {self.name} needs the evaluated lineage draws"
        return ["introspect", "train-choreographer", "--variant", "bbrl", "--episodes", str(EPISODES),
                "--eval-every", str(EVAL_EVERY), "--eval-episodes", str(EVAL_EPISODES), "--seed", str(seed),
                "--behaviours", _rel(beh), *self.flags(), "--out", _rel(RUNS / self.name / f"seed_{seed}")]


ROWS = {r.name: r for r in [
    Row("g", "shipped FE, Gymnasium's environment (random goals, yaw ±0.3)", (), against=(),
        label="Gymnasium's env, the same MuJoCo"),
    Row("a", "shipped FE, lineage environment, not re-cloned", LINEAGE),
    Row("b", "the lineage draw with the highest fixed-order success", LINEAGE),
    Row("c", f"the lineage draw nearest {AUTHORS_CEILING} fixed-order success", LINEAGE,
        label="the same behaviours on the lineage env"),
    # c's control: its behaviours without the lineage env, so that the draw and the env are told apart
    Row("cg", "row c's behaviours in Gymnasium's environment (c without the lineage env)", (), picks="c",
        against=("c", "g")),
]}


def draw_scores() -> dict[str, float]:
    """Fixed-order success of each evaluated lineage draw, by folder name."""
    out = {}
    for path in sorted(DRAWS.glob(f"seed_*/{EVALUATION}")):
        out[path.parent.name] = float(json.loads(path.read_text())["success"])
    return out


def _exe() -> str:
    return str(Path(sys.executable).parent / "introspect")


def _call(cmd: list[str], log: Path) -> int:
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as fh:
        return subprocess.call([_exe(), *cmd[1:]], cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT)


def fixed_order(row: Row) -> None:
    """The row's behaviours in the fixed order on the row's env (``FIXED_ORDER``): what a run can reach."""
    done = RUNS / row.name / FIXED_ORDER
    if done.exists():
        return
    log = RUNS / row.name / "fixed_order.log"
    cmd = ["introspect", "evaluate-behaviours", "--behaviours", _rel(row.behaviours() or SHIPPED), *row.flags(),
           "--episodes", str(FIXED_ORDER_EPISODES), "--json"]
    if _call(cmd, log) != 0:
        raise Failed(f"row {row.name}: evaluate-behaviours failed ({_rel(log)})")
    done.write_text(log.read_text().strip().splitlines()[-1] + "\n")


def carry() -> None:
    """Each finished run's record, each row's fixed-order evaluation and each evaluated draw, into ``carry/``."""
    if not finished_runs(RUNS):
        raise UsageError(f"no finished run under {_rel(RUNS)}: nothing to carry")
    runs, draws = carry_study(RUNS, DRAWS, CARRIED, CARRIED_DRAWS, (FIXED_ORDER,), EVALUATION)
    print(f"{_rel(CARRIED)}: {runs} runs and {draws} draws added")


def restore() -> None:
    """What ``carry/`` holds that ``runs/`` does not, copied back (so ``run`` goes on where a carry stopped)."""
    runs, draws = carry_study(CARRIED, CARRIED_DRAWS, RUNS, DRAWS, (FIXED_ORDER,), EVALUATION)
    if runs or draws:
        print(f"{runs} finished runs and {draws} draws copied back from {_rel(CARRIED.parent)}", flush=True)


def run(names: list[str], workers: int) -> None:
    restore()
    for n in names:
        fixed_order(ROWS[n])
    jobs = [ROWS[n].command(s) for s in SEEDS for n in names]  # seed-major: a cut-short study stays balanced

    def one(cmd: list[str]) -> int:
        out = ROOT / cmd[cmd.index("--out") + 1]
        if (out / "result.json").exists():
            return 0
        rc = _call(cmd + ["--json"], out.parent / f"{out.name}.log")
        print(f"{_rel(out)}: exit {rc}", flush=True)
        return rc

    with ThreadPoolExecutor(workers) as pool:
        failed = [cmd for cmd, rc in zip(jobs, pool.map(one, jobs)) if rc != 0]
    if failed:
        raise Failed(f"{len(failed)} runs failed (their .log beside each run folder)")


def clone(draws: list[int], workers: int) -> None:
    """Each draw: cloned on the lineage env (the reference schedule and gripper commands, cloning seed d), its
    fixed-order success there (``evaluation.json``) and its fe-diagnostics row (``diagnostics.json``)."""

    def one(d: int) -> int:
        out = DRAWS / f"seed_{d}"
        steps = [
            (out / "behaviours.pt", ["introspect", "train-behaviours", "--seed", str(d), *LINEAGE, *CLONING,
                                     "--out", _rel(out)]),
            (out / EVALUATION, ["introspect", "evaluate-behaviours", "--behaviours", _rel(out), *LINEAGE,
                                "--episodes", str(FIXED_ORDER_EPISODES), "--json"]),
            (out / "diagnostics.json", ["introspect", "fe-diagnostics", "--behaviours", _rel(out), "--json"]),
        ]
        for done, cmd in steps:
            if done.exists():
                continue
            log = DRAWS / f"seed_{d}.{cmd[1]}.log"
            rc = _call(cmd, log)
            print(f"draw {d} {cmd[1]}: exit {rc}", flush=True)
            if rc != 0:
                return rc
            if cmd[-1] == "--json":  # its last line is the record
                done.write_text(log.read_text().strip().splitlines()[-1] + "\n")
        return 0

    with ThreadPoolExecutor(workers) as pool:
        failed = [d for d, rc in zip(draws, pool.map(one, draws)) if rc != 0]
    if failed:
        raise Failed(f"draws failed: {failed} (their .log files in {_rel(DRAWS)})")


# ----------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class RowData:
    """One finished row, as docs/baseline/lineage/rows.json keeps it (the runs themselves are not committed)."""

    name: str
    what: str
    behaviours: str
    ceiling: float  # the behaviours' fixed-order success on the row's env
    seeds: list[int]
    first: list[int | None]  # per seed: first evaluation at >= THRESHOLD (None: censored at ``last``)
    first_relative: list[int | None]  # per seed: first evaluation at >= THRESHOLD x ceiling
    last: list[int]  # per seed: its last evaluation episode
    blocks: list[float]  # greedy training success per 100-episode block, mean over seeds
    final: list[float]  # per seed: the last evaluation's success


def row_data(row: Row) -> RowData | None:
    dirs = [RUNS / row.name / f"seed_{s}" for s in SEEDS]
    if not all((d / "result.json").exists() for d in dirs) or not (RUNS / row.name / FIXED_ORDER).exists():
        return None
    ceiling = float(json.loads((RUNS / row.name / FIXED_ORDER).read_text())["success"])
    runs = [load_run(d) for d in dirs]
    return RowData(row.name, row.description(), _rel(row.behaviours() or SHIPPED), ceiling, list(SEEDS),
                   [episodes_to_reach(r.eval_episodes, r.eval_success, THRESHOLD) for r in runs],
                   [episodes_to_reach(r.eval_episodes, r.eval_success, THRESHOLD * ceiling) for r in runs],
                   [int(r.eval_episodes[-1]) for r in runs],
                   [round(float(x), 4) for x in np.mean([block_means(r.train_success) for r in runs], axis=0)],
                   [float(r.eval_success[-1]) for r in runs])


def _p(p: float) -> str:
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def _learned(first: list[int | None], by: int) -> int:
    return sum(f is not None and f <= by for f in first)


def fisher_lines(rows: list[RowData]) -> list[str]:
    """Each row against each of the authors' batches, its sentence built from its own numbers."""
    lines = []
    by_name = {r.name: r for r in rows}
    for r in rows:
        k, n = _learned(r.first, EPISODES), len(r.seeds)
        for other in (by_name[x] for x in ROWS[r.name].against if x in by_name):
            ok, on = _learned(other.first, EPISODES), len(other.seeds)
            p = float(stats.fisher_exact([[k, n - k], [ok, on - ok]]).pvalue)
            verdict = f"they differ (p = {_p(p)})" if p < 0.05 else f"cannot tell apart at these sizes (p = {_p(p)})"
            lr = logrank_p(r.first, r.last, other.first, other.last)
            timing = ("no run of either learned" if lr is None else
                      f"the log-rank test of their times to learn: p = {_p(lr)}")
            lines.append(f"- **{r.name}** against **{other.name}** ({ROWS[other.name].label}): {k} of {n} against "
                         f"{ok} of {on} learned by {EPISODES}; Fisher's exact test: {verdict}; {timing}.")
        for name, what, ak, an, _, _ in AUTHORS:
            p = float(stats.fisher_exact([[k, n - k], [ak, an - ak]]).pvalue)
            verdict = (f"fewer of ours learned (p = {_p(p)})" if p < 0.05 and k / n < ak / an else
                       f"more of ours learned (p = {_p(p)})" if p < 0.05 else
                       f"cannot tell apart at these sizes (p = {_p(p)})")
            lines.append(f"- **{r.name}** against batch {name} ({what}: {ak} of {an} learned): {k} of {n} learned by "
                         f"{EPISODES}; Fisher's exact test: {verdict}.")
    return lines


def figure(rows: list[RowData], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for r in rows:
        t = time_to_learn(r.first, r.last)  # Kaplan-Meier: with one training length, the plain fraction
        x = np.r_[t.x, EPISODES]
        # the legend names the row; the table says what it is
        (line,) = ax.step(x, np.r_[t.fraction, t.fraction[-1]], where="post", label=f"row {r.name}")
        ax.fill_between(x, np.r_[t.low, t.low[-1]], np.r_[t.high, t.high[-1]], step="post", alpha=0.15,
                        color=line.get_color())
    ax.errorbar([EPISODES], [1.0], yerr=[[1.0 - float(stats.binomtest(10, 10).proportion_ci().low)], [0.0]],
                fmt="k*", capsize=3, label="authors' batch A (10 of 10, read off their figure)")
    ax.set(xlabel="training episode", ylabel=f"runs learned (first evaluation ≥ {100 * THRESHOLD:g} %)", ylim=(0, 1.05),
           xlim=(0, 1.04 * EPISODES))  # room for the authors' marker at the end
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draws_table() -> list[str]:
    """The lineage draws: each one's fixed-order success on the lineage env, valid or not, and its
    ``fe-diagnostics`` readings."""
    out = ["The FE draws cloned on the lineage environment (`python scripts/lineage_study.py clone`: the reference "
           "schedule, `--grasp-gripper reference`, cloning seed = draw; fixed-order success over "
           f"{FIXED_ORDER_EPISODES} episodes there; valid: ≥ 0.95):", "",
           "| draw | fixed-order success | valid | fc2 std per dim | mean abs fc2 | "
           "greedy variability raw / centred / standardised |", "|---|---|---|---|---|---|"]
    for done in sorted(DRAWS.glob(f"seed_*/{EVALUATION}")):
        success = float(json.loads(done.read_text())["success"])
        diag_file = done.parent / "diagnostics.json"
        d = json.loads(diag_file.read_text()) if diag_file.exists() else None
        g = d["greedy_variability"] if d else None
        read = (f"{d['fc2_std_per_dim']:.3f} | {d['fc2_mean_abs']:.3f} | "
                f"{g['raw']:.2f} / {g['centred']:.2f} / {g['standardised']:.2f}") if d and g else "— | — | —"
        out.append(f"| {done.parent.name} | {success:.3f} | {'yes' if success >= VALID else 'no'} | {read} |")
    return out if len(out) > 4 else []


def table(commits: list[str]) -> None:
    checked = [check_commit(ROOT, c) for c in commits]
    made_at = checked[0] if len(checked) == 1 else f"{', '.join(checked[:-1])} and {checked[-1]}"
    restore()
    rows = [d for d in (row_data(r) for r in ROWS.values()) if d is not None]
    if not rows:
        raise UsageError(f"no finished row under {_rel(RUNS)}: nothing written")
    CARRY.mkdir(parents=True, exist_ok=True)
    figure(rows, CARRY / "fraction-learned.png")
    (CARRY / "rows.json").write_text(json.dumps([asdict(r) for r in rows], indent=1) + "\n")
    lines = ["## BBRL on the authors' environment", "",
             f"The lineage environment (protocol §2: `--goal fixed --block-yaw one_sided`). Each row: "
             f"{len(SEEDS)} seeds × {EPISODES} training episodes, a greedy evaluation of {EVAL_EPISODES} "
             f"episodes every {EVAL_EVERY}. Made by `python scripts/lineage_study.py run ROW` and `... table` "
             f"at commit{'s' if len(commits) > 1 else ''} {made_at} on a 2-core AMD EPYC VM, "
             f"MuJoCo {mujoco.__version__}. \"Learned\": the run's first "
             f"evaluation at ≥ {100 * THRESHOLD:g} %, or at ≥ {100 * THRESHOLD:g} % of its behaviours' own fixed-order "
             "success on the row's env (the ceiling). The authors' statistic: the greedy training success "
             "in 100-episode blocks, mean over the runs (their test process plays blocks of greedy episodes). "
             "The median time to learn is the Kaplan-Meier median (a run that never learns is censored at its last "
             "evaluation; `analysis/aggregate.py`).",
             "", TABLE_HEADER + " learned by 1 000 / 2 000 (≥ 80 %) | learned by 2 000 (≥ 80 % of the ceiling) | "
             "median time to learn [95 %] | block success at 1 000 / 2 000 | final success (mean) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        n = len(r.seeds)
        lines.append(f"| {r.name} | {r.what} | `{r.behaviours}` ({r.ceiling:.3f}) | {_learned(r.first, 1000)}/{n} / "
                     f"{_learned(r.first, EPISODES)}/{n} | {_learned(r.first_relative, EPISODES)}/{n} | "
                     f"{median_time_to_learn(r.first, EPISODES)} | {r.blocks[9]:.2f} / {r.blocks[-1]:.2f} | "
                     f"{np.mean(r.final):.2f} |")
    for name, what, ak, an, b1, b2 in AUTHORS:
        lines.append(f"| authors {name} | {what}; values read off their figure | about 0.85 | — / {ak}/{an} | — | — | "
                     f"{b1:.2f} / {b2:.2f} | — |")
    lines += ["", *draws_table()]
    lines += ["", "![The fraction of runs learned by each episode (Kaplan-Meier), with exact 95 % bands: no run is "
              "censored before the end]"
              "(baseline/lineage/fraction-learned.png)", "", *fisher_lines(rows), "", "The commands:", ""]
    lines += [f"- **{r.name}**: `{' '.join(ROWS[r.name].command(0))}` (seeds 0-{SEEDS[-1]})" for r in rows]
    write_section(DOC, START, END, lines, TABLE_HEADER)
    print(DOC)


def main() -> None:
    ap = Parser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train the rows' runs")
    r.add_argument("rows", nargs="+", choices=tuple(ROWS))
    r.add_argument("--workers", type=int, default=2)
    c = sub.add_parser("clone", help="clone, evaluate and diagnose lineage FE draws")
    c.add_argument("draws", nargs="+", type=int)
    c.add_argument("--workers", type=int, default=2)
    t = sub.add_parser("table", help="docs/baseline.md's section, its figure and rows.json")
    t.add_argument("--commit", required=True, nargs="+", help="the commit(s) the runs were made at")
    sub.add_parser("carry", help="copy the finished runs' records into carry/lineage")
    a = ap.parse_args()
    if a.cmd == "carry":
        carry()
    elif a.cmd == "run":
        run(a.rows, a.workers)
    elif a.cmd == "clone":
        clone(a.draws, a.workers)
    else:
        table(a.commit)


if __name__ == "__main__":
    sys.exit(run_main(main))

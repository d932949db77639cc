"""BBRL across feature-network draws: the FE as the unit of replication (docs/baseline.md's FE section).

One trained feature network (FE) is one draw. This study runs the BBRL baseline (raw fc2, the
reference's phase commands: row c of ``scripts/baseline_study.py``) for 20 seeds on each of four FEs,
and once for 5 000 episodes on the shipped FE, all with the real CLI:

    python scripts/fe_study.py plan                  # which FEs, from runs/fe-draws/*/diagnostics.json
    python scripts/fe_study.py run [--workers 2]     # every FE row, then the long row; finished runs skipped
    python scripts/fe_study.py run --rows shipped approach_10000 --seeds 0-9
    python scripts/fe_study.py table --commit C [C2 ...]  # rewrites the FE section of docs/baseline.md (the runs' code)
    python scripts/fe_study.py carry DEST            # finished runs and draws, small enough to commit

The FEs (``scripts/fe_draws.py`` clones and diagnoses them):

- ``shipped``: the package's behaviours (seed 0, 2 500 / 2 000 / 3 000 episodes);
- ``approach_10000``: seed 0 with the approach stage continued to 10 000 episodes;
- ``highest`` and ``lowest``: among the other valid draws (``seed_1`` ... ``seed_6``, ``converged``), the
  ones with the highest and the lowest greedy variability of raw fc2 (the decisions whose greedy choice
  varies across episodes at initialisation: a greedy learner's only exploration);
- ``converged``: the draw stopped by the stated convergence criterion (the reference's "until converged"),
  when it is valid and neither of those two.

``python scripts/fe_headline.py A B --commit C`` compares two ``reproduce`` sweeps of experiment 2 on two FEs
(``scripts/presets/``): each variant's gain over BBRL and over the scaling control.

Runs go to ``runs/fe-study/<fe>/seed_<s>``, seed-major (seed 0 on every FE, then seed 1, ...), so a
study cut short still has every FE at the same seeds. A run folder resumes with the same command.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from doc_section import check_commit, median_time_to_learn, write_section
from fe_draws import DIAGNOSTICS, ROOT, SHIPPED, VALID_SUCCESS
from fe_draws import RUNS as DRAWS
from fe_draws import table as draws_table
from introspect.errors import UsageError
from introspect.experiments.analysis.results import load_run
from introspect.experiments.analysis.summarize import summarize_group
from run_record import copy_record, finished_runs  # scripts/run_record.py, beside this script
from script_main import Failed, Parser, run_main

RUNS = ROOT / "runs" / "fe-study"
COMMITTED_DRAWS = ROOT / "docs" / "baseline" / "fe-draws"  # the draws the docs' commands name, as committed
DOC = ROOT / "docs" / "baseline.md"
SEEDS = range(20)
EPISODES, EVAL_EVERY, EVAL_EPISODES = 2000, 100, 20
LONG = ("long", range(10), 5000, 250, 20)  # the shipped FE's long row: seeds, episodes, eval every, eval episodes
FIXED = ("shipped", "approach_10000")
CANDIDATES = tuple(f"seed_{s}" for s in range(1, 7)) + ("converged",)
# The authors' BBRL, read from their figures (images/bbrl_success.png: 10 runs x 2 000 episodes, mean about
# 0.57 at 1 000 and 0.83 at 2 000 with a band of about +-0.05, so all 10 runs learned; images/bbrl.png:
# about 0.60 at 1 000 and a plateau near 0.80 over 5 000 episodes).
AUTHORS_LEARNED, AUTHORS_RUNS = 10, 10
START, END = "<!-- fe_study.py table: start -->", "<!-- fe_study.py table: end -->"
TABLE_HEADER = "| row | FE | fixed-order success |"  # the FE rows' table: never rewritten with fewer rows


@dataclass(frozen=True)
class FeRow:
    """One FE row: the behaviours folder its runs read, and why it is in the study."""

    name: str  # the row, and its folder under runs/fe-study
    draw: str  # the draw's name in runs/fe-draws (``shipped`` for the package's behaviours)
    why: str

    @property
    def behaviours(self) -> Path:
        return SHIPPED if self.draw == "shipped" else draw_folder(self.draw)

    def command(self, seed: int, episodes: int = EPISODES, every: int = EVAL_EVERY,
                eval_episodes: int = EVAL_EPISODES, folder: str | None = None) -> list[str]:
        out = RUNS / (folder or self.name) / f"seed_{seed}"
        return ["introspect", "train-choreographer", "--variant", "bbrl", "--episodes", str(episodes),
                "--eval-every", str(every), "--eval-episodes", str(eval_episodes), "--seed", str(seed),
                "--behaviours", _rel(self.behaviours), "--out", _rel(out)]


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def draw_folder(draw: str) -> Path:
    """A draw's folder: cloned on this machine (runs/fe-draws), else the committed copy (docs/baseline/fe-draws)."""
    here = DRAWS / draw
    return here if (here / DIAGNOSTICS).exists() or not (COMMITTED_DRAWS / draw).is_dir() else COMMITTED_DRAWS / draw


def diagnostics(draw: str) -> dict | None:
    f = draw_folder(draw) / DIAGNOSTICS
    return json.loads(f.read_text()) if f.exists() else None


def metric(d: dict) -> float:
    return float(d["greedy_variability"]["raw"])


def plan() -> tuple[list[FeRow], list[str]]:
    """The study's FE rows, and what keeps any from being chosen yet."""
    rows, missing = [], []
    for draw in FIXED:
        if diagnostics(draw) is None:
            missing.append(f"{draw}: not cloned and diagnosed yet")
        else:
            rows.append(FeRow(draw, draw, "the package's behaviours" if draw == "shipped"
                              else "approach cloned to 10 000 episodes"))
    found = {c: diagnostics(c) for c in CANDIDATES}
    missing += [f"{c}: not cloned and diagnosed yet" for c, d in found.items() if d is None]
    if not any(d is None for d in found.values()):
        valid = {c: d for c, d in found.items() if d["fixed_order_success"] >= VALID_SUCCESS}
        if len(valid) >= 2:
            hi = max(valid, key=lambda c: (metric(valid[c]), c))
            lo = min(valid, key=lambda c: (metric(valid[c]), c))
            rows.append(FeRow("highest", hi, f"highest greedy variability of the draws ({metric(valid[hi]):.2f})"))
            rows.append(FeRow("lowest", lo, f"lowest greedy variability of the draws ({metric(valid[lo]):.2f})"))
            if "converged" in valid and "converged" not in (hi, lo):  # the reference's "until converged"
                rows.append(FeRow("converged", "converged", "approach stopped by the convergence criterion "
                                  "(scripts/fe_draws.py)"))
        else:
            missing.append(f"only {len(valid)} valid draws among {', '.join(CANDIDATES)}")
    return rows, missing


def _seed_range(text: str) -> range:
    a, _, b = text.partition("-")
    try:
        lo, hi = int(a), int(b or a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be N or N-M, got {text!r}") from None
    if not 0 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"seeds must be N or N-M with 0 <= N <= M, got {text!r}")
    return range(lo, hi + 1)


def run(names: list[str] | None, seeds: range, long: bool, workers: int) -> None:
    rows, missing = plan()
    for m in missing:
        print(f"not yet: {m}", flush=True)
    chosen = [r for r in rows if names is None or r.name in names]
    jobs = [(r, r.command(s)) for s in seeds for r in chosen]
    if long and any(r.name == "shipped" for r in rows):
        shipped = next(r for r in rows if r.name == "shipped")
        _, lseeds, eps, every, n_eval = LONG
        jobs += [(shipped, shipped.command(s, eps, every, n_eval, folder="long")) for s in lseeds if s in seeds]
    exe = str(Path(sys.executable).parent / "introspect")

    def one(job: tuple[FeRow, list[str]]) -> int:
        _, cmd = job
        out = ROOT / cmd[cmd.index("--out") + 1]
        if (out / "result.json").exists():
            return 0
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out.parent / f"{out.name}.log", "w") as log:
            rc = subprocess.call([exe, *cmd[1:], "--json"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        print(f"{_rel(out)}: exit {rc}", flush=True)
        return rc

    with ThreadPoolExecutor(workers) as pool:
        failed = [cmd for cmd, rc in zip(jobs, pool.map(one, jobs)) if rc != 0]
    if failed:
        raise Failed(f"{len(failed)} runs failed (their .log beside each run folder)")


# ----------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class RowResult:
    row: FeRow
    seeds: list[int]
    learned: int
    locked: list[str]
    at: dict[int, float]  # mean evaluation success at these episodes
    mean_success: tuple[float, float, float]  # mean, CI
    values: tuple[float, float, float]  # mean state value at approach, grasp, retract
    first: list[int | None]  # per seed, the first evaluation episode at >= 80 %
    last: int  # the last evaluation episode (every seed's: one training length)

    @property
    def n(self) -> int:
        return len(self.seeds)


def finished_seeds(folder: str, seeds: range) -> list[int]:
    return [s for s in seeds if (RUNS / folder / f"seed_{s}" / "result.json").exists()]


def row_result(row: FeRow, folder: str, seeds: range, at: tuple[int, ...]) -> RowResult | None:
    done = finished_seeds(folder, seeds)
    if not done:
        return None
    g, _ = summarize_group([load_run(RUNS / folder / f"seed_{s}") for s in done], n_resamples=2000)
    per = g.seed_outcomes.per_seed
    eps = list(g.eval_episodes)
    curve = {e: g.success_mean[eps.index(e)] for e in at if e in eps}
    ms = g.mean_success
    values = tuple(g.state_values[k].mean for k in ("approach", "grasp", "retract"))
    return RowResult(row, done, sum(o.reached for o in per),
                     [f"s{s} {o.tail_sequence}" for s, o in zip(done, per) if o.locked],
                     curve, (ms.mean, ms.ci[0], ms.ci[1]), values,  # type: ignore[arg-type]
                     [o.episodes_to_threshold if o.reached else None for o in per], int(g.last_eval_episode))


def clopper_pearson(k: int, n: int) -> tuple[float, float]:
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    return float(ci.low), float(ci.high)


def spearman_exact(x: list[float], y: list[float]) -> tuple[float, float]:
    """Spearman's ρ and its exact two-sided permutation p (every pairing of a few FEs: scipy's t-approximation
    gives p = 0 for a perfect order of 4)."""
    rho = float(stats.spearmanr(x, y).statistic)
    res = stats.permutation_test((x, y), lambda a, b: stats.spearmanr(a, b).statistic, permutation_type="pairings",
                                 n_resamples=np.inf, alternative="two-sided")  # inf: every pairing, exactly
    return rho, float(res.pvalue)


def _fmt_p(p: float) -> str:
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def tests(results: list[RowResult]) -> list[str]:
    """The across-FE questions, each answered by its named test and built from its own numbers."""
    if len(results) < 2:
        return []
    rates = [r.learned / r.n for r in results]
    metrics = [metric(diagnostics(r.row.draw) or {}) for r in results]
    lines = []
    if len(results) >= 3:
        rho, p = spearman_exact(metrics, rates)
        rho_m, p_m = spearman_exact(metrics, [r.mean_success[0] for r in results])
        n = len(results)
        lines.append(f"- **Does the metric order the FEs' learn rates?** Spearman's rank correlation of the raw "
                     f"greedy variability with the learn rate over the {n} FE rows: ρ = {rho:+.2f}, "
                     f"p = {_fmt_p(p)}; with the mean success over training: ρ = {rho_m:+.2f}, p = {_fmt_p(p_m)} "
                     f"(exact two-sided permutation p over the {math.factorial(n)} orders; with {n} FEs even a "
                     f"perfect order gives p = {2 / math.factorial(n):.3f}).")
    table = np.array([[r.learned, r.n - r.learned] for r in results])
    if table[:, 0].sum() and table[:, 1].sum():
        chi2, p, dof, _ = stats.chi2_contingency(table)
        lines.append(f"- **Is the spread across FEs larger than binomial noise?** χ² test of homogeneity of the "
                     f"learn rates ({len(results)} FEs × learned / not): χ² = {chi2:.2f}, {dof} degrees of freedom, "
                     f"p = {_fmt_p(p)}.")
    else:
        lines.append("- **Is the spread across FEs larger than binomial noise?** Every seed of every row "
                     f"{'learned' if table[:, 1].sum() == 0 else 'failed'}: no spread to test.")
    by_name = {r.row.name: r for r in results}
    if "highest" in by_name and "lowest" in by_name:
        h, lo = by_name["highest"], by_name["lowest"]
        _, p = stats.fisher_exact([[h.learned, h.n - h.learned], [lo.learned, lo.n - lo.learned]])
        lines.append(f"- The planned contrast, highest against lowest metric: {h.learned}/{h.n} against "
                     f"{lo.learned}/{lo.n} learned, Fisher's exact test p = {_fmt_p(p)}.")
    for r in results:
        _, p = stats.fisher_exact([[r.learned, r.n - r.learned],
                                   [AUTHORS_LEARNED, AUTHORS_RUNS - AUTHORS_LEARNED]])
        lines.append(f"- {r.row.name} against the authors' BBRL ({AUTHORS_LEARNED} of {AUTHORS_RUNS} runs, read "
                     f"from their figure): {r.learned}/{r.n}, Fisher's exact test p = {_fmt_p(p)}.")
    return lines


def _row_line(r: RowResult, episodes: tuple[int, ...]) -> str:
    lo, hi = clopper_pearson(r.learned, r.n)
    d = diagnostics(r.row.draw) or {}
    g = {k: d.get("greedy_variability", {}).get(k, math.nan) for k in ("raw", "centred", "standardised")}
    seeds = f"{r.seeds[0]}-{r.seeds[-1]}" if r.seeds == list(range(r.seeds[0], r.seeds[-1] + 1)) else str(r.seeds)
    curve = " / ".join(f"{r.at[e]:.2f}" if e in r.at else "-" for e in episodes)
    locked = f"{len(r.locked)}" + (": " + ", ".join(r.locked) if r.locked else "")
    m, mlo, mhi = r.mean_success
    vals = " / ".join(f"{v:+.2f}" for v in r.values)
    return (f"| {r.row.name} | `{r.row.draw}` | {d.get('fixed_order_success', math.nan):.3f} | "
            f"{g['raw']:.2f} / {g['centred']:.2f} / {g['standardised']:.2f} | "
            f"{r.n} ({seeds}) | {r.learned}/{r.n} = {r.learned / r.n:.2f} [{lo:.2f}, {hi:.2f}] | "
            f"{median_time_to_learn(r.first, r.last)} | {locked} | "
            f"{curve} | {m:.2f} [{mlo:.2f}, {mhi:.2f}] | {vals} |")


def table(commits: list[str]) -> None:
    made_at = " and ".join(check_commit(ROOT, c) for c in commits)
    if len(commits) > 1:
        made_at += " (the runs were made at these commits; the code between them leaves a sweep's artifacts " \
                   "byte-identical)"
    rows, missing = plan()
    at = (1000, 2000)
    results = [r for r in (row_result(row, row.name, SEEDS, at) for row in rows) if r is not None]
    lines = ["## BBRL across feature-network draws", "",
             f"Every row: BBRL on raw fc2 with the reference's phase commands (row c above), {EPISODES} training "
             f"episodes, a greedy evaluation of {EVAL_EPISODES} episodes every {EVAL_EVERY}, seeds 0-{SEEDS[-1]}; "
             "only the behaviours (and so the FE) differ. Made by `python scripts/fe_draws.py run` (the draws) and "
             f"`python scripts/fe_study.py run` then `... table` on a 2-core AMD EPYC VM, at commit {made_at}.", "",
             "The draws, and what each FE gives the actor-critic to read (`introspect fe-diagnostics --behaviours B "
             "--sequence-episodes 20`; valid: fixed-order success ≥ 0.95):", "", draws_table(draw_folder).rstrip(), "",
             TABLE_HEADER + " greedy variability raw / centred / standardised | seeds | "
             "learned (reached 80 %) [Clopper–Pearson 95 %] | median time to learn [95 %] | locked | "
             "mean curve at 1 000 / 2 000 | "
             "mean success over training [bootstrap 95 %] | mean state values (approach / grasp / retract) |",
             "|" + "---|" * 11, *(_row_line(r, at) for r in results), ""]
    if missing:
        lines += ["Not run yet: " + "; ".join(missing) + ".", ""]
    lines += tests(results)
    shipped = next((r for r in rows if r.name == "shipped"), None)
    name, lseeds, eps, every, n_eval = LONG
    long = row_result(shipped, name, lseeds, (1000, 2000, 5000)) if shipped else None
    if long is not None:
        lo, hi = clopper_pearson(long.learned, long.n)
        curve = " / ".join(f"{long.at[e]:.2f}" if e in long.at else "-" for e in (1000, 2000, 5000))
        lines += ["", f"**The long row** (the shipped FE, {long.n} of {len(lseeds)} seeds × {eps} episodes, "
                  f"evaluation of {n_eval} every {every}): mean curve at 1 000 / 2 000 / 5 000: {curve} (the "
                  f"authors' 5 000-episode figure: about 0.60 at 1 000 and a plateau near 0.80); "
                  f"{long.learned}/{long.n} seeds reached 80 % [{lo:.2f}, {hi:.2f}], median time to learn "
                  f"{median_time_to_learn(long.first, long.last)} (Kaplan-Meier); locked: "
                  f"{len(long.locked)}{': ' + ', '.join(long.locked) if long.locked else ''}."]
    lines += ["", "Commands (seed 0; the others change `--seed` and the folder):", ""]
    lines += [f"- **{r.name}** ({r.why}): `{' '.join(r.command(0))}`" for r in rows]
    if shipped:
        lines.append(f"- **long**: `{' '.join(shipped.command(0, eps, every, n_eval, folder=name))}` "
                     f"(seeds 0-{lseeds[-1]})")
    write_section(DOC, START, END, lines, TABLE_HEADER)
    print(_rel(DOC))


# ----------------------------------------------------------------------------- does the headline survive?
# ----------------------------------------------------------------------------- carrying across a stop
def carry(dest: Path) -> None:
    """Copy the finished runs (their CSVs and records) and every draw folder (finished or with its
    checkpoint) into DEST, built beside it and renamed at the end. Unfinished runs start over."""
    if dest.exists() and any(dest.iterdir()):
        raise UsageError(f"{dest} is not empty")
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    kept = 0
    for run_dir in finished_runs(RUNS):
        copy_record(RUNS / run_dir, tmp / "fe-study" / run_dir)
        kept += 1
    draws = 0
    for folder in sorted(p for p in DRAWS.iterdir() if p.is_dir() and p.name != "logs") if DRAWS.exists() else []:
        shutil.copytree(folder, tmp / "fe-draws" / folder.name, ignore=shutil.ignore_patterns(".lock", "*.tmp"))
        draws += 1
    if dest.exists():
        dest.rmdir()
    tmp.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, dest)
    print(f"{dest}: {kept} finished runs, {draws} draw folders; resume with "
          f"`cp -r {dest}/fe-draws {dest}/fe-study runs/` and the same run commands")


def main() -> None:
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("plan")
    r = sub.add_parser("run")
    r.add_argument("--rows", nargs="+", choices=["shipped", "approach_10000", "highest", "lowest", "converged"])
    r.add_argument("--seeds", type=_seed_range, default=SEEDS, help="N or N-M (default 0-19)")
    r.add_argument("--no-long", action="store_true", help="leave out the shipped FE's 5 000-episode row")
    r.add_argument("--workers", type=int, default=2)
    t = sub.add_parser("table")
    t.add_argument("--commit", required=True, nargs="+", help="the commit (or commits) whose code made the runs")
    c = sub.add_parser("carry")
    c.add_argument("dest", type=Path)
    a = p.parse_args()
    if a.cmd == "plan":
        rows, missing = plan()
        for row in rows:
            print(f"{row.name}: {row.draw} ({row.why})")
        for m in missing:
            print(f"not yet: {m}")
    elif a.cmd == "run":
        if a.workers < 1:
            p.error("--workers must be positive")
        run(a.rows, a.seeds, not a.no_long, a.workers)
    elif a.cmd == "table":
        table(a.commit)
    else:
        carry(a.dest)


if __name__ == "__main__":
    sys.exit(run_main(main))

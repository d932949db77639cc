"""Does the headline survive another feature network? Experiment 2 of ``reproduce`` sweeps, one FE each, side
by side in docs/baseline.md: every variant's mean success and its gain over BBRL and over the scaling control.

    python scripts/fe_headline.py runs/fe-shipped runs/fe-lowest --commit C   # C: the sweeps' code

The sweeps are ``introspect reproduce --preset-file scripts/presets/NAME.json --out runs/NAME``; a second call
replaces the section it wrote.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from fe_study import DOC, _fmt_p, _rel, clopper_pearson  # scripts/fe_study.py, beside this script
from introspect.errors import UsageError
from introspect.experiments.analysis.report import SUMMARY_JSON
from introspect.experiments.analysis.summary import Difference, GroupSummary, SweepSummary, Welch
from introspect.experiments.presets import PRESET_FILE
from introspect.loading import read_json
from script_main import Parser, run_main  # scripts/script_main.py, beside this script

HEAD_START, HEAD_END = "<!-- fe_headline.py: start -->", "<!-- fe_headline.py: end -->"


def _ci_pp(d: Difference) -> str:
    lo, hi = d.ci if len(d.ci) == 2 else (None, None)
    if d.diff is None or lo is None or hi is None:
        return "-"
    return f"{100 * d.diff:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"


def _p(w: Welch | None) -> str:
    return "-" if w is None or w.p is None else _fmt_p(w.p)


def headline(sweeps: list[Path], commit: str) -> None:
    """Experiment 2 of each sweep (one FE each): every variant's mean success, its gain over BBRL and over
    the scaling control (percentage points, bootstrap 95 % CI, Welch's p), into docs/baseline.md."""
    lines = ["## Does the headline survive another FE?", "",
             "Experiment 2 on each FE, its VAE recorded and trained on that FE's own activations, with the real "
             f"CLI (`introspect reproduce --preset-file scripts/presets/NAME.json --out runs/NAME`, commit {commit}). "
             "Gains are in percentage points of mean success over training, with their bootstrap 95 % CI and "
             "Welch's p.", ""]
    for root in sweeps:
        summary = SweepSummary.from_json(read_json(root / SUMMARY_JSON, "summary"))
        preset = read_json(root / PRESET_FILE, "preset")
        e2 = summary.experiment2
        if e2 is None:
            raise UsageError(f"{root} has no experiment 2")
        bbrl = e2.variants["bbrl"]
        lo, hi = clopper_pearson(bbrl.seed_outcomes.reached, bbrl.n_seeds)
        cloned = (f"behaviours cloned for {' / '.join(map(str, preset['behaviour_episodes']))} episodes"
                  if preset["train_behaviours"] else "the shipped behaviours")
        if preset.get("goal", "random") != "random" or preset.get("block_yaw", "symmetric") != "symmetric":
            cloned += f", on the lineage env (goal {preset.get('goal')}, block yaw {preset.get('block_yaw')})"
        sizes = (f"{preset['exp2_seeds']} seeds × {preset['episodes']} episodes, evaluation of "
                 f"{preset['eval_episodes']} episodes every {preset['eval_every']}, VAE on "
                 f"{preset['activation_episodes']} recorded episodes × {preset['vae_epochs']} epochs")
        lines += [f"**{preset['name']}** ({cloned}; {sizes}): BBRL learned in {bbrl.seed_outcomes.reached} of "
                  f"{bbrl.n_seeds} seeds [{lo:.2f}, {hi:.2f}], {bbrl.seed_outcomes.locked} locked; its mean curve "
                  f"at 1 000 / 2 000: {_curve_at(bbrl, 1000)} / {_curve_at(bbrl, 2000)}.", "",
                  "| variant | mean success | learned | gain over BBRL | Welch p | gain over the control | Welch p |",
                  "|---|---|---|---|---|---|---|"]
        for v, g in e2.variants.items():
            ms = g.mean_success
            over_b = e2.differences_vs_bbrl.get(v)
            over_c = e2.differences_vs_bbrl_scaled.get(v)
            lines.append(f"| {v} | {100 * (ms.mean or 0):.1f} % | {g.seed_outcomes.reached}/{g.n_seeds} | "
                         f"{_ci_pp(over_b.mean_success_gain) if over_b else '-'} | {_p(e2.welch_vs_bbrl.get(v))} | "
                         f"{_ci_pp(over_c.mean_success_gain) if over_c else '-'} | "
                         f"{_p(e2.welch_vs_bbrl_scaled.get(v))} |")
        lines.append("")
    section = "\n".join([HEAD_START, *lines, HEAD_END])
    old = DOC.read_text()
    if HEAD_START in old and HEAD_END in old:
        head, rest = old.split(HEAD_START, 1)
        new = head + section + rest.split(HEAD_END, 1)[1]
    else:
        new = old.rstrip("\n") + "\n\n" + section + "\n"
    tmp = DOC.with_suffix(".md.tmp")
    tmp.write_text(new)
    os.replace(tmp, DOC)
    print(_rel(DOC))


def _curve_at(g: GroupSummary, episode: int) -> str:
    eps = list(g.eval_episodes)
    v = g.success_mean[eps.index(episode)] if episode in eps else None
    return "-" if v is None else f"{v:.2f}"


def main() -> None:
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweeps", type=Path, nargs="+", help="reproduce folders, one FE each")
    p.add_argument("--commit", required=True, help="the commit whose code made the sweeps")
    a = p.parse_args()
    headline(a.sweeps, a.commit)


if __name__ == "__main__":
    sys.exit(run_main(main))

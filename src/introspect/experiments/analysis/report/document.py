"""The report as a document of typed blocks, built from a sweep summary: what it says, not how it looks
(``render`` writes it as Markdown and as HTML)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from introspect.experiments.analysis.judgement import ClaimRow, Judgement
from introspect.experiments.analysis.meta import RunMeta
from introspect.experiments.analysis.report.aggregates import aggregate_sections
from introspect.experiments.analysis.report.blocks import (
    DAGGER,
    FAILED_LABEL,
    VERDICTS,
    Block,
    Cell,
    Document,
    Figure,
    Paragraph,
    Section,
    Table,
    Written,
)
from introspect.experiments.analysis.report.draws import draws_items
from introspect.experiments.analysis.report.experiment4 import experiment4_items
from introspect.experiments.analysis.report.figures import caption
from introspect.experiments.analysis.report.numbers import (
    NONE,
    EpisodesToThreshold,
    NumberCI,
    Percent,
    PercentCI,
    Plain,
    PointsCI,
    PValue,
    SeedEpisodesToThreshold,
    ValueCI,
    WallTime,
)
from introspect.experiments.analysis.report.reading import in_report_order, noise_text, variant_label
from introspect.experiments.analysis.report.warnings import collapsed_levels, warning_sections
from introspect.experiments.analysis.results import DECISION_POINTS
from introspect.experiments.analysis.stats import LOCK_RULE
from introspect.experiments.analysis.summary import (
    BASELINE,
    CONTROL,
    FailedRun,
    GroupSummary,
    NoiseBlock,
    SweepSummary,
)
from introspect.introspection.health import MIN_RECON_R2
from introspect.introspection.records import SeparationScores

__all__ = ["DAGGER", "FAILED_LABEL", "VERDICTS", "Block", "Document", "Figure", "Paragraph", "Section", "Table",
           "build_document"]

# --------------------------------------------------------------------------- table helpers


def _mark(v: str, collapsed: bool) -> str:
    """The variant's label, with † when it reads a collapsed VAE (every variant but bbrl)."""
    return f"{variant_label(v)} {DAGGER}" if collapsed and v != BASELINE else variant_label(v)


def _seed_counts(g: GroupSummary) -> tuple[str, str]:
    o = g.seed_outcomes
    locked = f"{o.locked}/{o.n}" + (f" ({o.undecided} too short to tell)" if o.undecided else "")
    return f"{o.reached}/{o.n}", locked


def _variant_table(block: NoiseBlock, full: bool, collapsed: bool = False) -> Table:
    variants, welch, diffs = block.variants, block.welch_vs_bbrl, block.differences_vs_bbrl
    ctl = CONTROL in variants
    welch_c, diffs_c = block.welch_vs_bbrl_scaled, block.differences_vs_bbrl_scaled
    header = ["variant", "seeds", "episodes to 80 % (mean curve)", "per-seed episodes to 80 % [CI]",
              "seeds reaching 80 %", "locked seeds", "final success [CI]", "mean success [CI]"]
    if full:
        header += [f"mean V({d}) [CI]" for d in DECISION_POINTS]
    header += ["gain vs bbrl (mean success)", "Welch p vs bbrl"]
    if ctl:
        header += ["gain vs control (mean success)", "Welch p vs control"]
    rows = []
    for v in in_report_order(variants):
        g = variants[v]
        row: list[str | Cell | Written] = [
            _mark(v, collapsed), str(g.n_seeds), EpisodesToThreshold(g), SeedEpisodesToThreshold(g),
            *_seed_counts(g), PercentCI(g.final_success), PercentCI(g.mean_success)]
        if full:
            row += [NumberCI(g.state_values.get(d)) for d in DECISION_POINTS]
        if v == BASELINE:
            row += ["(baseline)", "(baseline)"]
        else:
            row += [PointsCI(diffs[v].mean_success_gain if v in diffs else None),
                    PValue(welch[v].p if v in welch else None)]
        if ctl:
            row += (["(control)", "(control)"] if v == CONTROL else [NONE, NONE] if v == BASELINE else
                    [PointsCI(diffs_c[v].mean_success_gain if v in diffs_c else None),
                     PValue(welch_c[v].p if v in welch_c else None)])
        rows.append(row)
    return Table(header, rows)


def _value_diff_table(block: NoiseBlock, collapsed: bool = False) -> Table | None:
    diffs = block.differences_vs_bbrl
    if not diffs:
        return None
    header = ["variant", "final success gain [CI]"] + [f"Δ mean V({d}) [CI]" for d in DECISION_POINTS]
    rows: list[list[str | Cell | Written]] = []
    for v in in_report_order(diffs):
        d = diffs[v]
        rows.append([_mark(v, collapsed), PointsCI(d.final_success_gain),
                     *(ValueCI(d.state_value_diff.get(p)) for p in DECISION_POINTS)])
    return Table(header, rows)


def _or_dash(x: Any) -> str:
    """A recorded text, "—" where the record has none."""
    return NONE if x is None else str(x)


def _footnote(judged: Judgement) -> Paragraph:
    return Paragraph(f"{DAGGER} Reads a collapsed VAE (noise {collapsed_levels(judged)}: fewer than "
                     f"{judged.collapse_below} active latent units, see Experiment 1): this number measures a "
                     "degenerate, (almost) information-free input, not the paper's internal state.")


# --------------------------------------------------------------------------- the sections


def _claims_items(judged: Judgement) -> list[Block]:
    cmp_rows = judged.claims
    counts = {v: sum(1 for r in cmp_rows if r.agree is v) for v in (True, False, None)}
    needs = Counter(r.need.value if r.need else "a summary it can read" for r in cmp_rows if r.agree is None)
    why = f" ({', '.join(f'{n} need {need}' for need, n in needs.most_common())})" if needs else ""
    items: list[Block] = [Paragraph(f"{counts[True]} claim(s) agree, {counts[False]} disagree; {counts[None]} "
                                    f"cannot be told at this scale{why}. Each row's rule is the whole test; "
                                    "the claims and rules are one table, "
                                    "introspect.experiments.analysis.claims.CLAIMS.")]
    header = ["paper's claim", "paper", "ours", "verdict", "note", "rule"]

    def row(r: ClaimRow) -> list[str | Cell | Written]:
        ours = f"{r.ours_text or Plain(r.ours)}" + (f" {DAGGER}" if r.vae_collapsed else "")
        return [r.claim, Plain(r.paper), ours, Cell.verdict(r.agree), r.note or "", r.rule or ""]

    for exp, title in ((2, "Experiment 2 (no noise):"), (3, "Experiment 3 (noisy inputs; paper section "
                                                           "\"Experiment 3\", in words):")):
        group = [r for r in cmp_rows if r.experiment == exp]
        if not group:
            continue
        rules = {str(r.paper): r.rule or "" for r in group}
        if len(rules) * 3 <= len(group):  # few rules over many rows: state each once, below the table
            items += [Paragraph(title), Table(header[:-1], [row(r)[:-1] for r in group]),
                      Paragraph("The rules of these rows:"),
                      Table(["paper", "rule"], [[k, v] for k, v in rules.items()])]
        else:
            items += [Paragraph(title), Table(header, [row(r) for r in group])]
    if any(r.vae_collapsed for r in cmp_rows):
        items.append(_footnote(judged))

    ctl = judged.control_gains
    if ctl:
        def pp(x: float | None) -> str:
            return NONE if x is None else f"{x:+.1f} pp"
        lines: list[list[str | Cell | Written]] = []
        for c in ctl:
            lo, hi = c.gain_vs_control_ci_pp or (None, None)
            ci = "" if lo is None or hi is None else f" [{lo:+.1f}, {hi:+.1f}]"
            lines.append([_mark(c.variant, c.vae_collapsed), pp(c.gain_vs_bbrl_pp),
                          pp(c.gain_vs_control_pp) + ci, Percent(c.remaining, 0), PValue(c.welch_p_vs_control)])
        items += [Paragraph("Control (ours, not in the paper): bbrl_scaled feeds the actor-critic the FE's fc2 "
                            "standardised with the VAE file's input statistics. Of each internal-state variant's "
                            "gain over bbrl (mean success over training, percentage points), this much remains over "
                            "the control; what does not remain is explained by input scaling alone."),
                  Table(["variant", "gain vs bbrl", "gain vs control [CI]", "share of the gain that remains",
                         "Welch p vs control"], lines)]
    return items


def _scores_row(name: str, sc: SeparationScores | None) -> list[str | Written]:
    if sc is None:
        return [name, NONE, NONE, NONE]
    acc, sd = sc.knn_accuracy, sc.knn_accuracy_std
    return [name, NONE if acc is None else f"{acc:.3f}" + ("" if sd is None else f" ± {sd:.3f}"),
            Plain(sc.chance, ".3f"), Plain(sc.silhouette, ".3f")]


def _exp1_items(summary: SweepSummary, judged: Judgement, figures: Sequence[Path]) -> list[Block]:
    items: list[Block] = []
    exp1 = summary.experiment1
    if exp1 is not None:
        items.append(Paragraph("The t-SNE of the VAE latent space (paper Fig. 4) is in the figures below. How "
                               f"well behaviours separate, on the {Plain(exp1.rows)} validation rows "
                               "(episodes the VAE never trained on): 5-fold cross-validated k-NN accuracy of the "
                               "behaviour label (chance: the largest class's share) and the silhouette score (−1 to "
                               "1; ≈ 0: no clean clusters), for the 50-d latent means and for the raw 256 "
                               "activations."))
        items.append(Table(["representation", "k-NN accuracy", "chance", "silhouette"],
                           [_scores_row("VAE latent means (50)", exp1.latent),
                            _scores_row("raw activations (256)", exp1.raw_activations)]))
    health = summary.vae or []
    if health:
        rows: list[list[str | Cell | Written]] = []
        for vae in health:
            h, collapsed = vae.health, judged.collapsed[vae.noise]
            if h is None:
                rows.append([noise_text(vae.noise), f"unreadable: {vae.problem}", NONE, NONE, "unknown", NONE,
                             NONE])
                continue
            std = h.standardize if h.standardize is not None else h.standardized
            worse = " (worse than the mean)" if vae.noise in judged.worse_than_mean_levels else ""
            rows.append([noise_text(vae.noise), f"{_or_dash(h.active_units)} of {_or_dash(h.latent)}",
                         f"{Plain(h.recon_r2, '.3f')}{worse}",
                         NONE if not h.kl_per_dim else f"{sum(x or 0 for x in h.kl_per_dim):.2f}",
                         "YES" if collapsed else "no", NONE if std is None else ("yes" if std else "no"),
                         Plain(h.rows)])
        active_above = next((vae.health.threshold for vae in health if vae.health is not None), None)
        items += [Paragraph("VAE health, one VAE per noise level. Active units: latent dimensions whose variance "
                            f"over the data of E[z|x] exceeds {0.01 if active_above is None else active_above:g} "
                            "(Burda et al. "
                            "2016); reconstruction R²: 1 − SSE/SST of the reconstruction from the mean, against "
                            f"predicting each dimension's mean (0: no better; below {MIN_RECON_R2:g}: worse, "
                            "flagged); collapsed: fewer than "
                            f"{judged.collapse_below} active units."),
                  Table(["noise", "active units", "recon R²", "total KL (nats)", "collapsed",
                         "standardised input", "rows"], rows)]
        kl = [f for f in figures if f.stem == "vae_kl_per_dim"]
        if kl:
            items.append(Figure(kl[0], caption(kl[0])))
    return items or [Paragraph("No VAE health or t-SNE result in this summary.")]


def _cost_items(summary: SweepSummary) -> list[Block]:
    items: list[Block] = []
    cost = summary.sweep_cost
    if cost is not None:
        rows: list[list[str | Cell | Written]] = [
            [k, Plain(b.count), WallTime(b.core_seconds), Percent(b.share), Plain(b.env_steps)]
            for k, b in sorted(cost.by_kind.items(), key=lambda kv: -(kv[1].core_seconds or 0))]
        items.append(Paragraph(f"Sweep wall time {WallTime(cost.wall_seconds)} on "
                               f"{Plain(cost.workers)} worker(s); "
                               f"{WallTime(cost.busy_core_seconds)} of busy core time (efficiency "
                               f"{Percent(cost.efficiency)}: busy core time / (workers × wall)); "
                               f"physics (MuJoCo stepping) {WallTime(cost.physics_seconds)}, "
                               f"{Percent(cost.physics_ratio)} of workers × wall. Per kind of job: its "
                               "core time (the jobs' wall time) and share of the busy core time."))
        if rows:
            items.append(Table(["job kind", "jobs", "core time", "share", "env steps"], rows))
    machine = summary.machine or {}
    if machine:
        text = "; ".join(f"{k}: {v}" for k, v in machine.items()) if isinstance(machine, Mapping) else str(machine)
        items.append(Paragraph(f"Machine: {text}."))
    return items


def _sections(summary: SweepSummary, judged: Judgement, draws: list[Block], exp4: list[Block] | None,
              figures: Sequence[Path], meta: RunMeta) -> list[Section]:
    """The report's sections, in order; the figures no section shows come in the "Figures" section.
    ``draws`` and ``exp4``: the blocks of the FE draws' table and of experiment 4 (None: not run)."""
    secs: list[Section] = warning_sections(summary, judged, meta.preset)

    rows: list[list[str | Cell | Written]] = [
        ["preset", _or_dash(meta.preset)], ["wall time", WallTime(meta.wall_time)], ["command", _or_dash(meta.command)],
        ["machine", _or_dash(meta.machine)], ["date", _or_dash(meta.date)]]
    if meta.sessions is not None:
        rows.append(["sessions (the wall time is their sum)", str(meta.sessions)])
    if summary.software is not None:  # a summary made before it was recorded has none
        rows += [["introspect version", summary.software.version], ["git commit", summary.software.commit]]
    incomplete = sum(bool(f.incomplete) for f in summary.failed)
    rows.append(["runs used / failed", f"{summary.n_runs.used} / {summary.n_runs.failed}"
                 + (f" ({incomplete} of them incomplete)" if incomplete else "")])
    secs.append(Section("Run", [Table(["", "this run"], rows)]))

    secs.append(Section("How close are we to the paper", _claims_items(judged)))
    secs.append(Section("Experiment 1: learning internal states", _exp1_items(summary, judged, figures)))

    exp2 = summary.experiment2
    if exp2 is not None:
        c = judged.collapsed[exp2.noise]
        items: list[Block] = [Paragraph(f"Noise {100 * float(exp2.noise):g} %. Success in %, 95 % bootstrap CIs over "
                           "seeds in brackets; gains in percentage points (pp). Welch's t-test compares per-seed "
                           "mean success over training against bbrl (and against the control, bbrl_scaled). Seeds "
                           "reaching 80 %: on their own evaluation curve; locked: see Methods."),
                 _variant_table(exp2, full=True, collapsed=c)]
        vd = _value_diff_table(exp2, collapsed=c)
        if vd:
            items += [Paragraph("Differences from bbrl (final success, mean state values over training):"), vd]
        if c:
            items.append(_footnote(judged))
        items += draws
        secs.append(Section("Experiment 2: internal-state variants", items))
    else:
        secs.append(Section("Experiment 2: internal-state variants", [Paragraph("Not run in this sweep.")]))

    exp3 = summary.experiment3
    if exp3 is not None and exp3.by_noise:
        header = ["noise"]
        exp3_rows: list[list[str | Cell | Written]] = []
        any_c = False
        for blk in exp3.by_noise:
            c = judged.collapsed[blk.noise]
            any_c = any_c or c
            table = _variant_table(blk, full=False, collapsed=c)
            header = ["noise"] + list(table.header)
            exp3_rows += [[noise_text(blk.noise), *row] for row in table.rows]
        items = [Table(header, exp3_rows)]
        if any_c:
            items.append(_footnote(judged))
        secs.append(Section("Experiment 3: robustness to noise", items))
    else:
        secs.append(Section("Experiment 3: robustness to noise", [Paragraph("Not run in this sweep.")]))

    secs += aggregate_sections(summary, figures)

    if exp4 is not None:
        secs.append(Section("Experiment 4 (ours, not in the paper): can the robot tell its own condition?", exp4))

    cost = _cost_items(summary)
    if cost:
        secs.append(Section("Where the time went", cost))

    failed = summary.failed
    faults = {j.output: j for j in summary.failed_jobs or []}

    def reason(f: FailedRun) -> str:  # the run's own diagnostic, and its job's fault where that says more
        job = faults.get(str(f.run_dir))
        return str(f.reason) if job is None or job.message in str(f.reason) else f"{f.reason} (job: {job.error})"

    if failed:
        secs.append(Section(f"Failed runs ({len(failed)}, excluded from all statistics)", [Table(
            ["experiment", "noise", "variant", "run directory", "reason"],
            [[Cell.failed(str(f.experiment)), Plain(f.noise), str(f.variant), str(f.run_dir), reason(f)]
             for f in failed])]))
    shown = {str(f.run_dir) for f in failed}
    jobs = [j for j in summary.failed_jobs or [] if j.output not in shown]
    if jobs:
        secs.append(Section(f"Failed jobs ({len(jobs)})", [
            Paragraph("Jobs that failed when the sweep last ran them; what they make is missing from this report. "
                      "Running the same command again retries them; a finished job whose record is damaged is made "
                      "again once its folder is removed."),
            Table(["job", "kind", "output", "reason"],
                  [[Cell.failed(j.key), j.kind, j.output,
                    j.error + (" (the machine is to blame)" if j.machine else "")] for j in jobs])]))

    extra = summary.unplanned_runs or []
    if extra:
        secs.append(Section(f"Run folders this preset does not plan ({len(extra)}, not used)",
                            [Paragraph(", ".join(map(str, extra)))]))

    placed = {b.path for sec in secs for b in sec.blocks if isinstance(b, Figure)}
    rest = [Figure(f, caption(f)) for f in figures if f not in placed]
    secs.append(Section("Figures", rest or [Paragraph("No figures.")]))
    secs.append(Section("Methods", [Paragraph(
        "Each seed is one sample. Curves show mean ± sample std over seeds, each seed's own curve as a thin "
        "line. Confidence intervals are 95 % "
        "percentile bootstrap intervals (scipy.stats.bootstrap, 10 000 resamples, fixed seed); a single "
        "seed or constant values give a zero-width interval. Episodes to 80 % is the first evaluation "
        "episode where the mean success curve reaches 80 %; its CI is over the per-seed values of the "
        "seeds that reached 80 % (seeds that never reached it count as missing). Final success is the "
        "last evaluation point; mean success is each seed's mean over its evaluation curve. State values "
        "are each seed's mean critic value at a decision point over the training episodes that reached it."),
        Paragraph("Aggregate metrics follow Agarwal et al., Deep Reinforcement Learning at the Edge of the "
                  "Statistical Precipice (NeurIPS 2021), with the definitions of their library rliable, written "
                  "over scipy: the IQM is the 25 % trimmed mean over seeds; the optimality gap is the mean of "
                  "max(0, 1 − success); P(X > Y) is the Mann-Whitney U over n_X·n_Y; the performance profile is "
                  "the fraction of seeds above each τ; each with a percentile bootstrap interval (10 000 "
                  "resamples, fixed seed). Time to learn is a time-to-event measure: the Kaplan-Meier estimate "
                  "(scipy.stats.ecdf, Greenwood's interval) of the fraction of seeds learned by each episode, "
                  "a seed that never learns censored at its last evaluation, and its median."),
        Paragraph(f"Locked seeds: {LOCK_RULE.replace('the threshold', '80 %')} (behaviour indices: 0 approach, "
                  "1 grasp, 2 retract; the train.csv \"behaviours\" column). Such a seed settled on a wrong order "
                  "of behaviours and stopped exploring.")]))
    return secs


def build_document(summary: SweepSummary, judged: Judgement, figures: Sequence[Path], meta: RunMeta) -> Document:
    """The report of a sweep summary and its judgement (:func:`~introspect.experiments.analysis.claims.judge`:
    the claims, the control, the collapsed VAEs); ``figures`` are image files that exist, ``meta`` as for
    :func:`~introspect.experiments.analysis.report.write_report`. It lays them out and computes nothing."""
    exp4 = experiment4_items(summary.experiment4, figures) if summary.experiment4 is not None else None
    draws = draws_items(summary)
    title = "Intrinsic Robotic Introspection — reproduction report"
    if meta.preset:
        title += f" (preset: {meta.preset})"
    return Document(title, _sections(summary, judged, draws, exp4, figures, meta))

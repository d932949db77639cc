"""A sweep's summary as dataclasses (protocol §7): every group of seeds, every comparison, what failed.

:func:`~.summarize.summarize_sweep` turns run folders into a :class:`SweepSummary`; ``to_json`` gives the
``summary.json`` document (NaN → null), and ``SweepSummary.from_json`` reads one back, so the
report, the claims and a user's notebook read the same record. Each value is the JSON-ready
number (None where missing); the numbers come from :mod:`.stats` on arrays.

What is per noise level is a list of records, each carrying its noise level as a number, sorted by it;
:func:`same_noise` is the one comparison of two levels. Schema 1 keyed them by strings (``"0.05"``, the
VAE health also ``"noise_0.05"``): ``SweepSummary.from_json`` converts such a document, and only there is
a noise level read from a string.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

from introspect.choreographer import VARIANTS
from introspect.experiments.analysis.summary_aggregates import GroupAggregates, Improvement
from introspect.experiments.sweep.cost import SweepCost
from introspect.experiments.sweep.failures import FailedJob
from introspect.introspection.health import COLLAPSED_BELOW, reconstructs_worse_than_mean
from introspect.introspection.records import TsneResult, VaeHealth
from introspect.machine import Software
from introspect.monitor.jobs import MonitorResult
from introspect.monitor.tasks import StateTables
from introspect.records import OMIT_NONE, JSONRecord

# 3: each group's aggregate metrics and each comparison's P(improvement) (2, still read, has neither: they are
# made from its own numbers); 2: noise levels as numbers in lists of records; 1 (still read): as string keys
SCHEMA_VERSION = 3
NOISE_TOLERANCE = 1e-9  # two noise levels closer than this are the same level
BASELINE = "bbrl"
CONTROL = "bbrl_scaled"  # our scaling control (not in the paper): bbrl with fc2 standardised
VARIANT_ORDER: tuple[str, ...] = VARIANTS  # the report's order
VARIANT_LABELS: dict[str, str] = {
    "bbrl": "BBRL (baseline)",
    "bbrl_scaled": "control: BBRL, scaled fc2",
    "means_fe": "2A: means + FE",
    "means": "2B: means",
    "means_logvar": "2C: means + log-var",
    "sample": "2D: sample",
}


# ----------------------------------------------------------------------------- the records
@dataclass(frozen=True)
class StatBlock(JSONRecord):
    """A statistic over seeds: mean, sample std, bootstrap CI, and each seed's value (None: missing)."""

    mean: float | None
    std: float | None
    ci: tuple[float | None, ...]
    n: int
    per_seed: list[float | None]


@dataclass(frozen=True)
class SeedOutcome(JSONRecord):
    reached: bool
    episodes_to_threshold: int | None
    locked: bool | None  # None: too few training episodes to tell
    tail_sequence: str | None
    tail_share: float | None
    tail_episodes: int


@dataclass(frozen=True)
class SeedOutcomes(JSONRecord):
    n: int
    reached: int
    locked: int
    undecided: int
    rule: str
    per_seed: list[SeedOutcome]


@dataclass(frozen=True)
class SeedsToThreshold(JSONRecord):
    per_seed: list[int | None]
    n_reached: int
    mean: float | None
    ci: tuple[float | None, ...]
    note: str


@dataclass(frozen=True)
class TrainCurves(JSONRecord):
    """The mean over seeds of each seed's training episode reward and success (moving averages)."""

    window: int
    episodes: list[int]
    reward: list[float | None]
    success: list[float | None]


@dataclass(frozen=True)
class ValueCurves(JSONRecord):
    """The mean over seeds of each seed's critic value at each decision point (moving averages)."""

    window: int
    episodes: list[int]
    approach: list[float | None]
    grasp: list[float | None]
    retract: list[float | None]

    def at(self, point: str) -> list[float | None]:
        """The curve of decision point ``point`` (one of ``results.DECISION_POINTS``)."""
        return {"approach": self.approach, "grasp": self.grasp, "retract": self.retract}[point]


@dataclass(frozen=True)
class GroupSummary(JSONRecord):
    """One variant's seeds at one noise level. Eval curves are aligned on the evaluation episodes
    common to all seeds; train curves are truncated to the shortest seed. ``value_curves`` and
    ``train_curves``: the mean over seeds of each seed's trailing moving average (``window``
    episodes), subsampled to at most 500 points, ``episodes`` their x values."""

    n_seeds: int
    run_dirs: list[str]
    eval_episodes: list[int]
    success_mean: list[float | None]
    success_std: list[float | None]
    success_ci_low: list[float | None]
    success_ci_high: list[float | None]
    success_per_seed: list[list[float | None]]
    threshold: float
    episodes_to_threshold: int | None  # read off the mean curve
    episodes_to_threshold_seeds: SeedsToThreshold
    seed_outcomes: SeedOutcomes
    final_success: StatBlock
    mean_success: StatBlock
    state_values: dict[str, StatBlock]  # per decision point: each seed's mean value over training
    value_curves: ValueCurves
    train_curves: TrainCurves
    n_train_episodes: int
    last_eval_episode: int
    aggregates: GroupAggregates | None = field(default=None, metadata=OMIT_NONE)  # None: not yet made


@dataclass(frozen=True)
class Welch(JSONRecord):
    t: float | None
    p: float | None
    n_a: int
    n_b: int
    mean_a: float | None
    mean_b: float | None


@dataclass(frozen=True)
class Difference(JSONRecord):
    diff: float | None
    ci: tuple[float | None, ...]


@dataclass(frozen=True)
class Comparison(JSONRecord):
    """A variant against the scaling control."""

    mean_success_gain: Difference
    final_success_gain: Difference


@dataclass(frozen=True)
class BaselineComparison(Comparison):
    """A variant against BBRL."""

    state_value_diff: dict[str, Difference] = field(default_factory=dict)
    episodes_to_threshold_diff: int | None = None


@dataclass(frozen=True)
class NoiseBlock(JSONRecord):
    """Every variant at one noise level, and each against the baseline and the control."""

    noise: float
    variants: dict[str, GroupSummary]
    welch_vs_bbrl: dict[str, Welch]
    differences_vs_bbrl: dict[str, BaselineComparison]
    welch_vs_bbrl_scaled: dict[str, Welch]
    differences_vs_bbrl_scaled: dict[str, Comparison]
    best_variant_by_mean_success: str | None
    # P(variant > bbrl) and P(variant > control), by variant (None: not yet made)
    improvement_vs_bbrl: dict[str, Improvement] | None = field(default=None, metadata=OMIT_NONE)
    improvement_vs_bbrl_scaled: dict[str, Improvement] | None = field(default=None, metadata=OMIT_NONE)


class NoiseRecord(Protocol):
    """A record of one noise level (a :class:`NoiseBlock`, a :class:`NoiseVaeHealth`)."""

    @property
    def noise(self) -> float: ...


NoiseRecordT = TypeVar("NoiseRecordT", bound=NoiseRecord)


def same_noise(a: float, b: float) -> bool:
    """Are ``a`` and ``b`` the same noise level (within :data:`NOISE_TOLERANCE`)?"""
    return abs(float(a) - float(b)) < NOISE_TOLERANCE


def at_noise(records: Sequence[NoiseRecordT], noise: float) -> NoiseRecordT | None:
    """The record of ``records`` at noise level ``noise``, or None."""
    return next((r for r in records if same_noise(r.noise, noise)), None)


@dataclass(frozen=True)
class NoiseExperiment(JSONRecord):
    """Experiment 3: its noise levels, and a block per level (sorted by noise)."""

    noise_levels: list[float]
    by_noise: list[NoiseBlock]

    def at(self, noise: float) -> NoiseBlock | None:
        """The block at noise level ``noise``, or None."""
        return at_noise(self.by_noise, noise)


@dataclass(frozen=True)
class NoiseVaeHealth(JSONRecord):
    """The health of the VAE trained at one noise level, or why its record could not be read (``problem``:
    ``vae.json`` unreadable, or numbers no VAE has; then ``health`` is None)."""

    noise: float
    health: VaeHealth | None
    problem: str | None = field(default=None, metadata=OMIT_NONE)


@dataclass(frozen=True)
class FailedRun(JSONRecord):
    experiment: int
    noise: float
    variant: str
    run_dir: str
    reason: str
    incomplete: bool = False  # cut short or unfinished (it may yet finish), not failed


@dataclass(frozen=True)
class RunCounts(JSONRecord):
    used: int
    failed: int


@dataclass(frozen=True)
class MonitoredRecord(JSONRecord):
    """One of experiment 4's records: its controller (a :class:`~.sweep.plan.Monitored` value), its noise
    level, its folder in the sweep, and what ``monitor`` recorded of it."""

    controller: str
    noise: float
    folder: str
    result: MonitorResult


@dataclass(frozen=True)
class Experiment4(JSONRecord):
    """Experiment 4 (ours, not in the paper): the monitored records, each task's tables (in the task's order),
    and the record whose figure the report shows (its folder; None: no figure)."""

    records: list[MonitoredRecord]
    tables: list[StateTables]
    figure: str | None = None


@dataclass(frozen=True, kw_only=True)
class SweepSummary(JSONRecord):
    """``summary.json``. The blocks come from the runs; ``experiment1`` (the t-SNE), ``vae`` (each
    noise level's VAE health, sorted by noise), ``sweep_cost``, ``machine``, ``unplanned_runs``,
    ``failed_jobs`` (each job that failed when the sweep last ran it, with its fault; left out when none
    did), ``experiment4`` (the monitor's records and tables) and ``software`` (the version and commit of the
    code that made the summary) are the sweep's records. ``machine`` stays
    a dict: what :func:`introspect.machine.machine_info` finds, whose keys depend on the platform and the
    libraries installed. ``experiment1`` and ``vae`` are the introspection stage's own records
    (:mod:`introspect.introspection.records`), open records: an older summary's keys they do not know are
    kept."""

    schema_version: int
    threshold: float
    baseline: str
    variant_order: list[str]
    variant_labels: dict[str, str]
    decision_points: list[str]
    value_window: int
    experiment2: NoiseBlock | None  # noise 0
    experiment3: NoiseExperiment | None
    failed: list[FailedRun]
    n_runs: RunCounts
    # experiment 2's runs at other noise levels than its first (sorted by noise)
    experiment2_extra_noise: list[NoiseBlock] | None = field(default=None, metadata=OMIT_NONE)
    unplanned_runs: list[str] | None = field(default=None, metadata=OMIT_NONE)
    experiment1: TsneResult | None = field(default=None, metadata=OMIT_NONE)
    vae: list[NoiseVaeHealth] | None = field(default=None, metadata=OMIT_NONE)
    sweep_cost: SweepCost | None = field(default=None, metadata=OMIT_NONE)
    machine: dict[str, Any] | None = field(default=None, metadata=OMIT_NONE)
    failed_jobs: list[FailedJob] | None = field(default=None, metadata=OMIT_NONE)
    # a sweep over feature-network draws: experiment 2 of each draw alone (``experiment2`` pools them)
    experiment2_by_draw: list[NoiseBlock] | None = field(default=None, metadata=OMIT_NONE)
    experiment4: Experiment4 | None = field(default=None, metadata=OMIT_NONE)
    # the package's version and git commit that made this summary (None: a summary made before it was recorded)
    software: Software | None = field(default=None, metadata=OMIT_NONE)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> SweepSummary:
        """A ``summary.json`` document of this schema or of schema 1 or 2 (converted), as this schema's record
        (an older one's aggregate metrics are None: :func:`~.summarize.with_aggregates` makes them)."""
        return super().from_json(_upgraded(d))

    def vae_health_at(self, noise: float) -> VaeHealth | None:
        """The health of the VAE used at ``noise``, or None."""
        found = at_noise(self.vae or [], noise)
        return found.health if found is not None else None

    def vae_problem_at(self, noise: float) -> str | None:
        """Why the health of the VAE used at ``noise`` could not be read, or None."""
        found = at_noise(self.vae or [], noise)
        return found.problem if found is not None else None

    @property
    def collapse_threshold(self) -> int:
        """Fewer active units than this and a VAE counts as collapsed: the rule its health records
        (``introspection.health.COLLAPSED_BELOW`` when it was trained; today's for older summaries)."""
        for vae in self.vae or []:
            if vae.health is not None and isinstance(vae.health.collapsed_below, int):
                return vae.health.collapsed_below
        return COLLAPSED_BELOW

    def vae_collapsed(self, noise: float) -> bool:
        """Is the VAE at ``noise`` collapsed (``collapsed`` set, or fewer active units than the rule's)?
        False when the summary holds no health for it."""
        h = self.vae_health_at(noise)
        if h is None:
            return False
        au = h.active_units
        return bool(h.collapsed) or (isinstance(au, (int, float)) and au < self.collapse_threshold)

    def vae_worse_than_mean(self, noise: float) -> bool:
        """Does the VAE at ``noise`` reconstruct worse than the data's mean (R² < 0)? False when the summary
        holds no health for it."""
        h = self.vae_health_at(noise)
        return h is not None and reconstructs_worse_than_mean(h)


# ----------------------------------------------------------------------------- schema 1
def _schema1_noise(key: str) -> float:
    """The noise level of a schema-1 key (``"0.05"``, or the older ``"noise_0.05"``)."""
    try:
        return float(str(key).removeprefix("noise_"))
    except ValueError:
        raise ValueError(f"SweepSummary: schema-1 key {key!r} names no noise level") from None


def _block_noise(block: Any) -> float:
    """A noise block's own level (parsed JSON), to sort by."""
    noise = block.get("noise") if isinstance(block, Mapping) else None
    if isinstance(noise, bool) or not isinstance(noise, (int, float)):
        raise ValueError(f"SweepSummary: a noise block's noise is {noise!r}, not a number")
    return float(noise)


def _blocks_sorted(blocks: Any) -> Any:
    """Schema 1's noise blocks by key as schema 2's list, sorted by each block's own level."""
    return sorted(blocks.values(), key=_block_noise) if isinstance(blocks, Mapping) else blocks


def _upgraded(d: Mapping[str, Any]) -> Mapping[str, Any]:
    """``d`` in this schema: a schema-1 document's string-keyed noise levels as lists of records."""
    version = d.get("schema_version")
    if version == SCHEMA_VERSION:
        return d
    if version == 2:  # what schema 3 adds is optional: made from the summary's own numbers by with_aggregates
        return {**d, "schema_version": SCHEMA_VERSION}
    if version != 1:
        raise ValueError(f"SweepSummary: schema_version {version!r}; this version reads 1 to {SCHEMA_VERSION}")
    out = {**d, "schema_version": SCHEMA_VERSION}
    exp3 = d.get("experiment3")
    if isinstance(exp3, Mapping):
        out["experiment3"] = {**exp3, "by_noise": _blocks_sorted(exp3.get("by_noise"))}
    if "experiment2_extra_noise" in d:
        out["experiment2_extra_noise"] = _blocks_sorted(d["experiment2_extra_noise"])
    vae = d.get("vae")
    if isinstance(vae, Mapping):
        levels = {k: _schema1_noise(k) for k in vae}
        out["vae"] = [{"noise": levels[k], "health": vae[k]} for k in sorted(vae, key=lambda k: (levels[k], k))]
    return out

"""A sweep's summary as dataclasses (SPEC §7): every group of seeds, every comparison, what failed.

:func:`~.summarize.summarize_sweep` turns run folders into a :class:`SweepSummary`; ``to_json`` gives the
``summary.json`` document (NaN → null), and ``SweepSummary.from_json`` reads one back, so the
report, the claims and a user's notebook read the same record. Each value is the JSON-ready
number (None where missing); the numbers come from :mod:`.stats` on arrays.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Union

from introspect.choreographer import VARIANTS
from introspect.experiments.stats import to_jsonable
from introspect.introspection.vae import COLLAPSED_BELOW

SCHEMA_VERSION = 1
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
OMIT_NONE = {"omit_none": True}  # field metadata: the key is left out of the JSON when the value is None


# ----------------------------------------------------------------------------- JSON <-> dataclasses
def _to_json(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {f.name: _to_json(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not (f.metadata.get("omit_none") and getattr(value, f.name) is None)}
    if isinstance(value, Mapping):
        return {str(k): _to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_json(v) for v in value]
    return to_jsonable(value)


def _from_json(tp: Any, value: Any) -> Any:
    """``value`` (parsed JSON) as type ``tp``: dataclasses, list/tuple/dict of them, optional ones."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in args if a is not type(None)]
        return _from_json(inner[0], value) if len(inner) == 1 else value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ValueError(f"{tp.__name__}: expected an object, got {type(value).__name__}")
        hints = typing.get_type_hints(tp)
        names = {f.name for f in dataclasses.fields(tp)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ValueError(f"{tp.__name__}: unknown field(s) {', '.join(unknown)}")
        return tp(**{k: _from_json(hints[k], v) for k, v in value.items()})
    if origin is list:
        return [_from_json(args[0], v) for v in value]
    if origin is tuple:
        return tuple(_from_json(args[0], v) for v in value)
    if origin is dict:
        return {k: _from_json(args[1], v) for k, v in value.items()}
    return value


class _JSON:
    def to_json(self) -> dict:
        return _to_json(self)

    @classmethod
    def from_json(cls, d: Mapping):
        return _from_json(cls, d)


# ----------------------------------------------------------------------------- the records
@dataclass(frozen=True)
class StatBlock(_JSON):
    """A statistic over seeds: mean, sample std, bootstrap CI, and each seed's value (None: missing)."""

    mean: Optional[float]
    std: Optional[float]
    ci: tuple[Optional[float], ...]
    n: int
    per_seed: list[Optional[float]]


@dataclass(frozen=True)
class SeedOutcome(_JSON):
    reached: bool
    episodes_to_threshold: Optional[int]
    locked: Optional[bool]  # None: too few training episodes to tell
    tail_sequence: Optional[str]
    tail_share: Optional[float]
    tail_episodes: int


@dataclass(frozen=True)
class SeedOutcomes(_JSON):
    n: int
    reached: int
    locked: int
    undecided: int
    rule: str
    per_seed: list[SeedOutcome]


@dataclass(frozen=True)
class SeedsToThreshold(_JSON):
    per_seed: list[Optional[int]]
    n_reached: int
    mean: Optional[float]
    ci: tuple[Optional[float], ...]
    note: str


@dataclass(frozen=True)
class GroupSummary(_JSON):
    """One variant's seeds at one noise level. Eval curves are aligned on the evaluation episodes
    common to all seeds; train curves are truncated to the shortest seed. ``value_curves`` and
    ``train_curves``: the mean over seeds of each seed's trailing moving average (``window``
    episodes), subsampled to at most 500 points, ``episodes`` their x values."""

    n_seeds: int
    run_dirs: list[str]
    eval_episodes: list[int]
    success_mean: list[Optional[float]]
    success_std: list[Optional[float]]
    success_ci_low: list[Optional[float]]
    success_ci_high: list[Optional[float]]
    success_per_seed: list[list[Optional[float]]]
    threshold: float
    episodes_to_threshold: Optional[int]  # read off the mean curve
    episodes_to_threshold_seeds: SeedsToThreshold
    seed_outcomes: SeedOutcomes
    final_success: StatBlock
    mean_success: StatBlock
    state_values: dict[str, StatBlock]  # per decision point: each seed's mean value over training
    value_curves: dict[str, Any]
    train_curves: dict[str, Any]
    n_train_episodes: int
    last_eval_episode: int


@dataclass(frozen=True)
class Welch(_JSON):
    t: Optional[float]
    p: Optional[float]
    n_a: int
    n_b: int
    mean_a: Optional[float]
    mean_b: Optional[float]


@dataclass(frozen=True)
class Difference(_JSON):
    diff: Optional[float]
    ci: tuple[Optional[float], ...]


@dataclass(frozen=True)
class Comparison(_JSON):
    """A variant against the scaling control."""

    mean_success_gain: Difference
    final_success_gain: Difference


@dataclass(frozen=True)
class BaselineComparison(Comparison):
    """A variant against BBRL."""

    state_value_diff: dict[str, Difference] = field(default_factory=dict)
    episodes_to_threshold_diff: Optional[int] = None


@dataclass(frozen=True)
class NoiseBlock(_JSON):
    """Every variant at one noise level, and each against the baseline and the control."""

    noise: float
    variants: dict[str, GroupSummary]
    welch_vs_bbrl: dict[str, Welch]
    differences_vs_bbrl: dict[str, BaselineComparison]
    welch_vs_bbrl_scaled: dict[str, Welch]
    differences_vs_bbrl_scaled: dict[str, Comparison]
    best_variant_by_mean_success: Optional[str]


@dataclass(frozen=True)
class NoiseExperiment(_JSON):
    noise_levels: list[float]
    by_noise: dict[str, NoiseBlock]


@dataclass(frozen=True)
class FailedRun(_JSON):
    experiment: int
    noise: float
    variant: str
    run_dir: str
    reason: str
    incomplete: bool = False  # cut short or unfinished (it may yet finish), not failed


@dataclass(frozen=True)
class RunCounts(_JSON):
    used: int
    failed: int


@dataclass(frozen=True)
class SweepSummary(_JSON):
    """``summary.json``. The blocks come from the runs; ``experiment1`` (the t-SNE), ``vae`` (each
    noise level's VAE health), ``sweep_cost``, ``machine`` and ``unplanned_runs`` are the sweep's records."""

    schema_version: int
    threshold: float
    baseline: str
    variant_order: list[str]
    variant_labels: dict[str, str]
    decision_points: list[str]
    value_window: int
    experiment2: Optional[NoiseBlock]  # noise 0
    experiment3: Optional[NoiseExperiment]
    failed: list[FailedRun]
    n_runs: RunCounts
    experiment2_extra_noise: Optional[dict[str, NoiseBlock]] = field(default=None, metadata=OMIT_NONE)
    unplanned_runs: Optional[list[str]] = field(default=None, metadata=OMIT_NONE)
    experiment1: Optional[dict[str, Any]] = field(default=None, metadata=OMIT_NONE)
    vae: Optional[dict[str, Any]] = field(default=None, metadata=OMIT_NONE)
    sweep_cost: Optional[dict[str, Any]] = field(default=None, metadata=OMIT_NONE)
    machine: Optional[dict[str, Any]] = field(default=None, metadata=OMIT_NONE)


# ----------------------------------------------------------------------------- reading a summary document
def _recorded_vae_health(summary: Mapping, noise: float) -> Mapping | None:
    """The health block of the VAE used at ``noise`` (``summary["vae"]``, keys ``noise_key`` or
    ``noise_0.05``-style), or None."""
    for k, h in ((summary.get("vae") if isinstance(summary, Mapping) else None) or {}).items():
        try:
            level = float(str(k).replace("noise_", ""))
        except ValueError:
            continue
        if abs(level - float(noise)) < 1e-9 and isinstance(h, Mapping):
            return h
    return None


def collapse_threshold(summary: Mapping) -> int:
    """Fewer active units than this and a VAE counts as collapsed: the rule its health records
    (``introspection.vae.COLLAPSED_BELOW`` when it was trained; today's for older summaries)."""
    for h in (summary.get("vae") or {}).values():
        if isinstance(h, Mapping) and isinstance(h.get("collapsed_below"), int):
            return h["collapsed_below"]
    return COLLAPSED_BELOW


def vae_collapsed(summary: Mapping, noise: float) -> bool:
    """Is the VAE at ``noise`` collapsed (``collapsed`` set, or fewer active units than the rule's)?
    False when the summary holds no health for it."""
    h = _recorded_vae_health(summary, noise)
    if h is None:
        return False
    au = h.get("active_units")
    return bool(h.get("collapsed")) or (isinstance(au, (int, float)) and au < collapse_threshold(summary))

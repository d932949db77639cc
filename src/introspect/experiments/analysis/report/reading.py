"""How the figures and the document read a sweep summary: variants in report order and their labels, the
VAE health per noise level."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from introspect.experiments.analysis.summary import VARIANT_LABELS, VARIANT_ORDER, SweepSummary, vae_noise_level
from introspect.introspection.records import VaeHealth


def variant_label(v: str) -> str:
    return VARIANT_LABELS.get(v, v)


def in_report_order(variants: Mapping[str, Any]) -> list[str]:
    return sorted(variants, key=lambda v: (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else 99, v))


def noise_of(key: str) -> float:
    """The noise level of a ``SweepSummary.vae`` key (``"0.05"``, or the older ``"noise_0.05"``); ValueError if
    it names none."""
    return vae_noise_level(key)


def vae_health_items(summary: SweepSummary) -> list[tuple[str, VaeHealth]]:
    """[(noise key, health)] of ``summary.vae``, by noise level."""
    vae = summary.vae or {}

    def level(k: str) -> float:
        try:
            return noise_of(k)
        except ValueError:
            return math.inf
    return [(k, vae[k]) for k in sorted(vae, key=lambda k: (level(k), k))]


def noise_text(k: str) -> str:
    try:
        return f"{100 * noise_of(k):g} %"
    except ValueError:
        return str(k)

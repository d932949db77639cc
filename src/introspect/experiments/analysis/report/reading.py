"""How the figures and the document read a sweep summary: variants in report order and their labels, noise
levels as text."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from introspect.experiments.analysis.summary import VARIANT_LABELS, VARIANT_ORDER


def variant_label(v: str) -> str:
    return VARIANT_LABELS.get(v, v)


def in_report_order(variants: Mapping[str, Any]) -> list[str]:
    return sorted(variants, key=lambda v: (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else 99, v))


def noise_text(noise: float) -> str:
    """A noise level as the report writes it: ``0.05 -> "5 %"``."""
    return f"{100 * noise:g} %"

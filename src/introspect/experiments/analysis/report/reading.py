"""How the figures and the document read a sweep summary: variants in report order, their labels and
colours, noise levels as text."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from introspect.experiments.analysis.summary import VARIANT_LABELS, VARIANT_ORDER

COLORS = {"bbrl": "#444444", "bbrl_scaled": "#8c564b", "means_fe": "#1f77b4", "means": "#ff7f0e",
          "means_logvar": "#2ca02c", "sample": "#d62728"}


def variant_color(v: str, i: int = 0) -> str:
    """A variant's colour in every figure (an unknown one: the ``i``-th of matplotlib's others)."""
    return COLORS.get(v, f"C{(i + 5) % 10}")


def variant_label(v: str) -> str:
    return VARIANT_LABELS.get(v, v)


def in_report_order(variants: Mapping[str, Any]) -> list[str]:
    return sorted(variants, key=lambda v: (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else 99, v))


def noise_text(noise: float) -> str:
    """A noise level as the report writes it: ``0.05 -> "5 %"``."""
    return f"{100 * noise:g} %"

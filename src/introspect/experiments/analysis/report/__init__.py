"""Figures and the HTML / Markdown report, pure functions of a sweep summary.

``summary`` is the :class:`~introspect.experiments.analysis.summary.SweepSummary` that
:func:`introspect.experiments.analysis.summarize.summarize_sweep` returns (equivalently,
``SweepSummary.from_json`` of ``summary.json``), so ``introspect report DIR`` can
rebuild the same report from finished runs. Figures are drawn with matplotlib's
Agg canvas (no pyplot global state); ``report.html`` is self-contained (images
as base64 data URIs, inline CSS, no external resources). Every file is written
atomically (temp file in the same folder + ``os.replace``).

The parts: ``figures`` (the matplotlib figures, their order and captions),
``document`` (what the report says, as sections of typed blocks, from the summary
and its judgement, :func:`~introspect.experiments.analysis.claims.judge`; the
cells and sentences hold ``numbers``' typed values, which say how each number
reads; ``reading`` names variants and noise levels) and ``render`` (the document
as Markdown and HTML, and the files).
"""

from introspect.experiments.analysis.report.figures import CAPTIONS, FIGURE_ORDER, make_figures
from introspect.experiments.analysis.report.render import (
    REPORT_HTML,
    REPORT_MD,
    SUMMARY_JSON,
    build_report,
    write_report,
    write_summary,
)

__all__ = ["CAPTIONS", "FIGURE_ORDER", "REPORT_HTML", "REPORT_MD", "SUMMARY_JSON", "build_report", "make_figures",
           "write_report", "write_summary"]

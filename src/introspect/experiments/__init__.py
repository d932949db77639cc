"""Experiments 1-3 of the paper: statistics over finished sweep runs (``stats``)
and the HTML / Markdown report with its figures (``report``)."""

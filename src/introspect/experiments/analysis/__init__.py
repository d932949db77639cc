"""What a sweep's runs say: a run's curves (``results``), statistics on arrays (``stats``), the summary
record (``summary``) and its computation (``summarize``), the paper's claims and their rules (``claims``,
``rules``, ``scale``), the report (``report``) and ``introspect report`` (``build``)."""

"""Stage 6, the experiments: the paper's figures and numbers from a sweep of every earlier stage.

- :mod:`.presets` (the sizes of a sweep) and :mod:`.layout` (every path in a sweep folder);
- :mod:`.sweep`: the plan, its schedule on a launcher, each job's run and cost, and the engine that
  resumes a sweep folder;
- :mod:`.analysis`: the runs' statistics, the summary, the paper's claims and the report;
- :mod:`.bench`: throughput against the physics bound, and ``reproduce --plan``'s projection;
- :mod:`.video` (a GIF of one episode) and :mod:`.jobs`, the entry points the CLI calls.
"""

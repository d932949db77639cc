"""The sweep: a preset planned as a job graph (``plan``), scheduled (``schedule``) on a launcher
(``launchers``), each job run to a typed return (``execute``) with its cost (``cost``), and the engine that
checks, locks and resumes a sweep folder (``engine``). It imports nothing of ``analysis``."""

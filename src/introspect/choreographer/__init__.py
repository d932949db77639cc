"""Stage 4: the choreographer, an LSTM actor-critic that orders the behaviours."""

# The actor-critic's possible inputs (SPEC §6 table); torch-free so `--help` stays fast.
VARIANTS = ("bbrl", "means_fe", "means", "means_logvar", "sample")
INTERNAL_STATE_VARIANTS = VARIANTS[1:]
PAPER_NAMES = {"bbrl": "BBRL", "means_fe": "2A", "means": "2B", "means_logvar": "2C", "sample": "2D"}

"""Stage 4: the choreographer, an LSTM actor-critic that orders the behaviours."""

# The actor-critic's possible inputs (SPEC §6 table), in the report's order; torch-free so `--help` stays fast.
# ``bbrl_scaled`` is our control (not in the paper): fc2 standardised with the VAE file's input statistics.
VARIANTS = ("bbrl", "bbrl_scaled", "means_fe", "means", "means_logvar", "sample")
INTERNAL_STATE_VARIANTS = ("means_fe", "means", "means_logvar", "sample")  # read the VAE encoder
VAE_VARIANTS = ("bbrl_scaled", *INTERNAL_STATE_VARIANTS)  # need --vae FILE (the control: only its statistics)
PAPER_NAMES = {"bbrl": "BBRL", "bbrl_scaled": "control", "means_fe": "2A", "means": "2B", "means_logvar": "2C",
               "sample": "2D"}

"""Stage 4: the choreographer, an LSTM actor-critic that orders the behaviours."""

# The actor-critic's possible inputs (protocol §6 table), in the report's order; torch-free so `--help` stays fast.
# ``bbrl_scaled`` is our control (not in the paper): fc2 standardised with the VAE file's input statistics.
VARIANTS = ("bbrl", "bbrl_scaled", "means_fe", "means", "means_logvar", "sample")
# Two rules, not one: the internal-state variants run the VAE encoder at every step (their cost, and what the
# paper compares); every variant that reads anything of a VAE file (the control only its input statistics) needs
# one to be built (--vae FILE, a VAE to make its readout).
INTERNAL_STATE_VARIANTS = ("means_fe", "means", "means_logvar", "sample")  # read the VAE encoder
VAE_VARIANTS = ("bbrl_scaled", *INTERNAL_STATE_VARIANTS)  # need --vae FILE (the control: only its statistics)
PAPER_VARIANTS = ("bbrl", *INTERNAL_STATE_VARIANTS)  # the paper's own (the control is ours)
INITS = ("reference", "xavier_all")  # the actor-critic's initialisations (actor_critic.ActorCritic says which is which)
PAPER_NAMES = {"bbrl": "BBRL", "bbrl_scaled": "control", "means_fe": "2A", "means": "2B", "means_logvar": "2C",
               "sample": "2D"}

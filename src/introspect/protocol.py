"""The paper's protocol sizes (protocol §7), in one place: the defaults of the stages' configs and of the
``paper`` preset both read them here."""

CLONING_EPISODES = (2500, 2000, 3000)  # behaviour cloning: approach, grasp, retract stages (the reference's)
RECORDED_EPISODES = 2000  # episodes whose activations make a VAE's dataset
VAE_EPOCHS = 100  # VAE training epochs
TRAINING_EPISODES = 2000  # choreographer training episodes per run
EVAL_EVERY = 100  # choreographer training episodes between evaluations
EVAL_EPISODES = 100  # episodes per evaluation
LATENT = 50  # the VAE's latent size: the internal state's dimension
EXP3_NOISE = (0.05, 0.10)  # experiment 3's sensor-noise levels

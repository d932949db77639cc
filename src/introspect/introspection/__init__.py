"""Introspection: record the feature net's activations, learn a VAE over them, and measure
how well its latent space separates the robot's behaviours (protocol §6)."""

from introspect.introspection.health import vae_health
from introspect.introspection.recorder import ACTIVATION_TYPES, ActivationRecorder
from introspect.introspection.records import (
    EpochLog,
    RecordingResult,
    SeparationScores,
    TsneResult,
    VaeHealth,
    VaeInfo,
    VaeTrainingResult,
)
from introspect.introspection.separation import (
    BEHAVIOUR_COLOURS,
    BEHAVIOURS,
    latent_means,
    plot_tsne,
    separation_scores,
    tsne_2d,
)
from introspect.introspection.vae import (
    INPUT_DIM,
    N_PARAMETERS,
    VAE,
    VAEConfig,
    load_vae,
    vae_loss,
)
from introspect.introspection.vae_training import split_by_episode, train_vae

__all__ = [
    "ACTIVATION_TYPES",
    "ActivationRecorder",
    "BEHAVIOUR_COLOURS",
    "BEHAVIOURS",
    "EpochLog",
    "INPUT_DIM",
    "N_PARAMETERS",
    "RecordingResult",
    "SeparationScores",
    "TsneResult",
    "VAE",
    "VAEConfig",
    "VaeHealth",
    "VaeInfo",
    "VaeTrainingResult",
    "latent_means",
    "load_vae",
    "plot_tsne",
    "separation_scores",
    "split_by_episode",
    "train_vae",
    "tsne_2d",
    "vae_health",
    "vae_loss",
]

"""Introspection: record the feature net's activations, learn a VAE over them, and measure
how well its latent space separates the robot's behaviours (protocol §6).

The stage's public names load on first use (PEP 562): importing one light module of the stage (its configs,
:mod:`.config`) does not load torch through this package, so ``introspect COMMAND --help`` answers at once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from introspect.lazy import lazy_exports

if TYPE_CHECKING:  # the same names, eagerly, for type checkers and editors
    from introspect.introspection.config import VAEConfig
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
    from introspect.introspection.vae import INPUT_DIM, N_PARAMETERS, VAE, load_vae, vae_loss
    from introspect.introspection.vae_training import split_by_episode, train_vae

_HOME = {  # public name -> the module that defines it
    "vae_health": "introspect.introspection.health",
    "ACTIVATION_TYPES": "introspect.introspection.recorder",
    "ActivationRecorder": "introspect.introspection.recorder",
    "EpochLog": "introspect.introspection.records",
    "RecordingResult": "introspect.introspection.records",
    "SeparationScores": "introspect.introspection.records",
    "TsneResult": "introspect.introspection.records",
    "VaeHealth": "introspect.introspection.records",
    "VaeInfo": "introspect.introspection.records",
    "VaeTrainingResult": "introspect.introspection.records",
    "BEHAVIOUR_COLOURS": "introspect.introspection.separation",
    "BEHAVIOURS": "introspect.introspection.separation",
    "latent_means": "introspect.introspection.separation",
    "plot_tsne": "introspect.introspection.separation",
    "separation_scores": "introspect.introspection.separation",
    "tsne_2d": "introspect.introspection.separation",
    "INPUT_DIM": "introspect.introspection.vae",
    "N_PARAMETERS": "introspect.introspection.vae",
    "VAE": "introspect.introspection.vae",
    "VAEConfig": "introspect.introspection.config",
    "load_vae": "introspect.introspection.vae",
    "vae_loss": "introspect.introspection.vae",
    "split_by_episode": "introspect.introspection.vae_training",
    "train_vae": "introspect.introspection.vae_training",
}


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

__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)

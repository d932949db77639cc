"""Introspection for a Stable-Baselines3 policy: record its activations, feed its internal state to a learner.

- :func:`record_sb3_activations` plays episodes of any SB3 model (PPO, SAC, ...) and records named
  modules of its policy with :class:`ActivationRecorder` (hooks on the policy's own modules: the
  policy runs its own ``predict``); :func:`save_activations` writes them with the keys of
  ``activations.npz`` (activations, labels, label_names, episodes, steps, meta).
- :class:`InternalStateObservation` appends the VAE's latent of the frozen policy's activations to
  each observation, so an unchanged learner (SB3, CleanRL, ...) trains with internal states.

``stable-baselines3`` is an optional extra (``introspect[sb3]``): it is imported inside the functions
that need it, so this module imports without it.
"""

from introspect.introspection.sb3.observation import SB3_VARIANTS, InternalStateObservation
from introspect.introspection.sb3.recording import (
    MAX_EPISODE_STEPS,
    NO_LABEL,
    SB3_SOURCE,
    LabelFn,
    dataset_problem,
    module_sha256,
    policy_layers,
    record_sb3_activations,
    save_activations,
)

__all__ = ["MAX_EPISODE_STEPS", "NO_LABEL", "SB3_SOURCE", "SB3_VARIANTS", "InternalStateObservation", "LabelFn",
           "dataset_problem", "module_sha256", "policy_layers", "record_sb3_activations", "save_activations"]

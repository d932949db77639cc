"""``InternalStateObservation``: the VAE's latent of a frozen policy's activations appended to each observation."""


from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from introspect.introspection.config import Point
from introspect.introspection.io import recording_problem
from introspect.introspection.recorder import ActivationRecorder
from introspect.introspection.records import VaeInfo
from introspect.introspection.sb3.recording import SB3_SOURCE, layer_names, module_sha256, policy_of, recording_meta
from introspect.introspection.vae import VAE

SB3_VARIANTS = ("means", "means_logvar", "sample", "scaled")  # what InternalStateObservation appends


class InternalStateObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Append a frozen policy's internal state to each (flat ``Box``) observation.

    ``variant``: ``"means"`` (the VAE's latent means of the policy's activations on this observation),
    ``"means_logvar"`` (means ⊕ log-variances), ``"sample"`` (a sample of q(z|x), seeded by ``seed``
    and reseeded by ``reset(seed=...)``) or ``"scaled"``, the scaling control: the activations
    themselves, standardised with the VAE's input statistics (no VAE), as the project's ``bbrl_scaled``.
    ``layers`` must be those the VAE was trained on (default :func:`policy_layers`), at the same ``point``.
    The policy and VAE are used under ``torch.no_grad`` in eval mode: nothing of them trains.

    ``recording``: the recording the VAE was trained on (what :func:`record_sb3_activations` returned, its
    ``meta``, or the :class:`~.records.VaeInfo` of a VAE file). Given, the wrapper refuses a VAE that is not
    its teacher's, with the check every user of a VAE makes (:func:`~.io.recording_problem`): the recording
    must be of this policy (its class and its weights' sha256), of these ``layers``, at this ``point``.
    Without it only the width is checked.
    """

    def __init__(self, env: gym.Env, policy: Any, vae: VAE, variant: str = "means",
                 layers: str | Sequence[str] | None = None, point: Point = "post", seed: int = 0,
                 recording: Mapping[str, Any] | VaeInfo | None = None) -> None:
        # recorded so that env.spec.make() rebuilds the wrapper (check_env does), in this process; not deep-copied:
        # the policy and the VAE are frozen, and a model's copy fails where its logger holds a stream (verbose=1)
        gym.utils.RecordConstructorArgs.__init__(self, _disable_deepcopy=True, policy=policy, vae=vae,
                                                 variant=variant, layers=layers, point=point, seed=seed,
                                                 recording=recording)
        gym.ObservationWrapper.__init__(self, env)
        if variant not in SB3_VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(SB3_VARIANTS)}")
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"InternalStateObservation needs a flat Box observation space, got {space}")
        if not isinstance(vae, VAE):
            raise ValueError(f"vae must be an introspect VAE (load_vae(state)), got {type(vae).__name__}")
        self.policy = policy_of(policy)
        self.policy.set_training_mode(False)
        self.vae = vae.eval()
        self.variant = variant
        self.layers = layer_names(layers, self.policy)
        self._recorder = ActivationRecorder(self.policy, self.layers, point=point)  # ValueError: unknown name
        if recording is not None:
            problem = recording_problem(recording_meta(recording), self.teacher_recording(point), "the teacher")
            if problem is not None:
                raise ValueError(f"the VAE {problem}")
        self._gen = torch.Generator().manual_seed(int(seed))
        width = self._activations(np.zeros(space.shape, dtype=space.dtype)).shape[-1]
        if width != vae.input_dim:
            raise ValueError(f"the VAE takes {vae.input_dim} inputs but layers {self.layers} give {width} "
                             "activations: train it on these layers' recording")
        extra = {"means": vae.latent, "sample": vae.latent, "means_logvar": 2 * vae.latent, "scaled": width}[variant]
        low = np.concatenate([np.broadcast_to(space.low, space.shape), np.full(extra, -np.inf)]).astype(np.float32)
        high = np.concatenate([np.broadcast_to(space.high, space.shape), np.full(extra, np.inf)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    def teacher_recording(self, point: str) -> dict[str, Any]:
        """What a recording of this wrapper's teacher states about its network (:func:`record_sb3_activations`'
        ``meta``)."""
        return {"source": SB3_SOURCE, "policy": type(self.policy).__name__, "layers": self.layers, "point": point,
                "policy_sha256": module_sha256(self.policy)}

    def _activations(self, obs: np.ndarray) -> torch.Tensor:
        """The policy's recorded activations (1 × D) on one observation, through its own ``predict``."""
        self._recorder.clear()
        with self._recorder:
            self.policy.predict(np.asarray(obs, dtype=self.env.observation_space.dtype), deterministic=True)
        missing = [n for n in self.layers if not self._recorder.calls(n)]
        if missing:
            raise ValueError(f"layer(s) {missing} did not run in the policy's predict; record the actor's layers")
        return self._recorder.activations().reshape(1, -1)

    def internal_state(self, obs: np.ndarray) -> np.ndarray:
        """What is appended to ``obs`` (float32, 1-D)."""
        x = self._activations(obs)
        with torch.no_grad():
            if self.variant == "scaled":
                out = self.vae.scale(x)
            else:
                mu, logvar = self.vae.encode(x)
                if self.variant == "means":
                    out = mu
                elif self.variant == "means_logvar":
                    out = torch.cat([mu, logvar], dim=-1)
                else:
                    out = self.vae.reparameterize(mu, logvar, self._gen)
        return out.reshape(-1).numpy().astype(np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(observation, dtype=np.float32), self.internal_state(observation)])

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:  # the same seed, the same samples: reset(seed) is reproducible
            self._gen.manual_seed(int(seed))
        return super().reset(seed=seed, options=options)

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

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from introspect.fileio import atomic_savez
from introspect.introspection.recorder import POINTS, ActivationRecorder
from introspect.introspection.vae import VAE

SB3_VARIANTS = ("means", "means_logvar", "sample", "scaled")  # what InternalStateObservation appends
NO_LABEL = "none"  # label name when the env gives no label: every row gets label 0

LabelFn = Callable[[np.ndarray, dict], int]


def _policy_of(model_or_policy: Any) -> nn.Module:
    """The policy network of an SB3 algorithm (``model.policy``), or the policy itself."""
    policy = getattr(model_or_policy, "policy", model_or_policy)
    if not isinstance(policy, nn.Module) or not hasattr(policy, "predict"):
        raise ValueError(f"expected a Stable-Baselines3 model or policy, got {type(model_or_policy).__name__}")
    return policy


def policy_layers(model_or_policy: Any) -> list[str]:
    """The hidden ``nn.Linear`` layers of the policy's actor MLP, in order: the layers recorded by default.

    ``mlp_extractor.policy_net.*`` for on-policy actor-critics (PPO, A2C), ``actor.latent_pi.*`` for SAC,
    ``actor.mu.*`` for TD3/DDPG (its last Linear is the action output, left out)."""
    policy = _policy_of(model_or_policy)
    modules = dict(policy.named_modules())
    for prefix, drop_last in (("mlp_extractor.policy_net", False), ("actor.latent_pi", False), ("actor.mu", True)):
        if prefix in modules:
            names = [f"{prefix}.{n}" for n, m in modules[prefix].named_children() if isinstance(m, nn.Linear)]
            names = names[:-1] if drop_last else names
            if names:
                return names
    raise ValueError(f"cannot find the actor's hidden layers of a {type(policy).__name__}; name them "
                     f"(layers=[...]) from: {[n for n in modules if n]}")


def _vec_env(env: Any, model: Any) -> Any:
    """``env`` (a gymnasium env or a VecEnv), else the model's own env, as a VecEnv."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

    if env is None:
        env = model.get_env() if hasattr(model, "get_env") else None
        if env is None:
            raise ValueError("the model has no env (loaded without one?): pass env=")
    if isinstance(env, VecEnv):
        return env
    if isinstance(env, gym.Env):
        return DummyVecEnv([lambda: env])
    raise ValueError(f"env must be a gymnasium.Env or an SB3 VecEnv, got {type(env).__name__}")


def record_sb3_activations(
    model: Any,
    layers: Sequence[str] | None = None,
    episodes: int = 100,
    seed: int = 0,
    env: Any = None,
    point: str = "post",
    deterministic: bool = True,
    label_fn: LabelFn | None = None,
    label_names: Sequence[str] | None = None,
    label_key: str = "label",
) -> dict[str, np.ndarray]:
    """Play ``episodes`` episodes of an SB3 ``model`` and record its policy's ``layers`` at each step.

    ``layers``: module names inside ``model.policy`` (default :func:`policy_layers`), on the path the
    policy's ``predict`` runs (for PPO, ``mlp_extractor.policy_net.*``, not ``value_net``). ``env``: a
    gymnasium env or VecEnv (default the model's own; the VecEnv is seeded with ``seed`` and reset).
    A row's label is ``label_fn(obs, info)`` if given, else ``info[label_key]`` where the env gives one
    (the info that came with the observation the policy saw), else 0 (label name ``"none"``).
    Only completed episodes are kept; ids count completions 0..episodes-1.

    Returns the arrays of an activation dataset (see :func:`save_activations`).
    """
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if point not in POINTS:
        raise ValueError(f"point must be one of {POINTS}, got {point!r}")
    policy = _policy_of(model)
    names = list(layers) if layers is not None else policy_layers(policy)
    venv = _vec_env(env, model)
    n_envs = venv.num_envs
    venv.seed(seed)
    obs = venv.reset()
    infos: list[dict] = [dict(i) for i in getattr(venv, "reset_infos", [{}] * n_envs)]
    if len(infos) != n_envs:
        infos = [{} for _ in range(n_envs)]
    labelled = label_fn is not None or any(label_key in i for i in infos)
    buffers: list[list[tuple[np.ndarray, int]]] = [[] for _ in range(n_envs)]
    finished: list[list[tuple[np.ndarray, int]]] = []
    returns: list[float] = []
    ep_return = np.zeros(n_envs)
    with ActivationRecorder(policy, names, point=point) as rec:  # ValueError on an unknown layer name
        while len(finished) < episodes:
            rec.clear()  # so a layer that did not run in this step's predict is noticed, not read stale
            action, _ = policy.predict(obs, deterministic=deterministic)
            acts = _recorded(rec, names, n_envs)
            for i in range(n_envs):
                row_obs = _env_row(obs, i)
                if label_fn is not None:
                    label = int(label_fn(row_obs, infos[i]))
                else:
                    label = int(infos[i].get(label_key, 0))
                buffers[i].append((acts[i], label))
            obs, rewards, dones, step_infos = venv.step(action)
            ep_return += rewards
            for i in range(n_envs):
                info = dict(step_infos[i])
                if dones[i]:
                    if len(finished) < episodes:
                        finished.append(buffers[i])
                        returns.append(float(ep_return[i]))
                    buffers[i], ep_return[i] = [], 0.0
                    # the next observation is the new episode's first: its info is the reset's
                    resets = getattr(venv, "reset_infos", None)
                    info = dict(resets[i]) if resets is not None and i < len(resets) else {}
                infos[i] = info
                labelled = labelled or label_key in info
    rows = [r for ep in finished for r in ep]
    labels = np.array([lab for _, lab in rows], dtype=np.int64)
    if labels.min() < 0:
        raise ValueError(f"labels must be non-negative ints, got {int(labels.min())}")
    if label_names is None:
        label_names = [str(k) for k in range(int(labels.max()) + 1)] if labelled else [NO_LABEL]
    if int(labels.max()) >= len(label_names):
        raise ValueError(f"label {int(labels.max())} has no name in label_names {list(label_names)}")
    meta = {"source": "stable-baselines3", "policy": type(policy).__name__, "layers": names, "point": point,
            "episodes": episodes, "seed": seed, "deterministic": deterministic,
            "mean_return": float(np.mean(returns))}
    return {
        "activations": np.stack([a for a, _ in rows]).astype(np.float32),
        "labels": labels,
        "label_names": np.array(list(label_names)),
        "episodes": np.concatenate([np.full(len(ep), k, dtype=np.int64) for k, ep in enumerate(finished)]),
        "steps": np.concatenate([np.arange(len(ep), dtype=np.int64) for ep in finished]),
        "returns": np.array(returns, dtype=np.float64),
        "meta": np.array(json.dumps(meta)),
    }


def _recorded(rec: ActivationRecorder, names: list[str], rows: int) -> np.ndarray:
    """This step's activations (rows × D); a ValueError naming a layer the policy did not run."""
    missing = [n for n in names if not rec.calls(n)]
    if missing:
        raise ValueError(f"layer(s) {missing} did not run in the policy's predict (a value-function layer?); "
                         "record the actor's layers")
    acts = rec.activations().reshape(rows, -1).numpy()
    return acts


def _env_row(obs: Any, i: int) -> Any:
    if isinstance(obs, dict):
        return {k: v[i] for k, v in obs.items()}
    return obs[i]


def save_activations(path: str | Path, dataset: dict[str, np.ndarray]) -> None:
    """Write a recorded dataset as an ``activations.npz`` (atomically; an existing file is refused)."""
    atomic_savez(path, exclusive=True, **dataset)


class InternalStateObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Append a frozen policy's internal state to each (flat ``Box``) observation.

    ``variant``: ``"means"`` (the VAE's latent means of the policy's activations on this observation),
    ``"means_logvar"`` (means ⊕ log-variances), ``"sample"`` (a sample of q(z|x), seeded by ``seed``
    and reseeded by ``reset(seed=...)``) or ``"scaled"``, the scaling control: the activations
    themselves, standardised with the VAE's input statistics (no VAE), as the project's ``bbrl_scaled``.
    ``layers`` must be those the VAE was trained on (default :func:`policy_layers`), at the same ``point``.
    The policy and VAE are used under ``torch.no_grad`` in eval mode: nothing of them trains.
    """

    def __init__(self, env: gym.Env, policy: Any, vae: VAE, variant: str = "means",
                 layers: Sequence[str] | None = None, point: str = "post", seed: int = 0) -> None:
        # recorded so that env.spec.make() rebuilds the wrapper (check_env does), in this process
        gym.utils.RecordConstructorArgs.__init__(self, policy=policy, vae=vae, variant=variant, layers=layers,
                                                 point=point, seed=seed)
        gym.ObservationWrapper.__init__(self, env)
        if variant not in SB3_VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(SB3_VARIANTS)}")
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"InternalStateObservation needs a flat Box observation space, got {space}")
        if not isinstance(vae, VAE):
            raise ValueError(f"vae must be an introspect VAE (load_vae(state)), got {type(vae).__name__}")
        self.policy = _policy_of(policy)
        self.policy.set_training_mode(False)
        self.vae = vae.eval()
        self.variant = variant
        self.layers = list(layers) if layers is not None else policy_layers(self.policy)
        self._recorder = ActivationRecorder(self.policy, self.layers, point=point)  # ValueError: unknown name
        self._gen = torch.Generator().manual_seed(int(seed))
        width = self._activations(np.zeros(space.shape, dtype=space.dtype)).shape[-1]
        if width != vae.input_dim:
            raise ValueError(f"the VAE takes {vae.input_dim} inputs but layers {self.layers} give {width} "
                             "activations: train it on these layers' recording")
        extra = {"means": vae.latent, "sample": vae.latent, "means_logvar": 2 * vae.latent, "scaled": width}[variant]
        low = np.concatenate([np.broadcast_to(space.low, space.shape), np.full(extra, -np.inf)]).astype(np.float32)
        high = np.concatenate([np.broadcast_to(space.high, space.shape), np.full(extra, np.inf)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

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

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:  # the same seed, the same samples: reset(seed) is reproducible
            self._gen.manual_seed(int(seed))
        return super().reset(seed=seed, options=options)

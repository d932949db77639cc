"""Record a Stable-Baselines3 policy's activations (``record_sb3_activations``) and write them with the keys of
``activations.npz`` (``save_activations``); SB3 itself is imported only where it is needed."""


from __future__ import annotations

import json
import numbers
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from introspect.errors import UsageError
from introspect.fileio import atomic_savez
from introspect.introspection.config import POINTS, Point
from introspect.introspection.recorder import ActivationRecorder
from introspect.introspection.records import VaeInfo
from introspect.loading import module_sha256

NO_LABEL = "none"  # label name when the env gives no label: every row gets label 0
SB3_SOURCE = "stable-baselines3"  # a recording's "source"
MAX_EPISODE_STEPS = 100_000  # record_sb3_activations' default bound on an episode's steps
MAX_LABEL = 2**62  # a label is an int64

LabelFn = Callable[[np.ndarray, dict[str, Any]], int]  # (observation, the env's info) -> label


def policy_of(model_or_policy: Any) -> Any:  # an SB3 BasePolicy (SB3 is an optional extra)
    """The policy network of an SB3 algorithm (``model.policy``), or the policy itself."""
    policy = getattr(model_or_policy, "policy", model_or_policy)
    if not isinstance(policy, nn.Module) or not hasattr(policy, "predict"):
        raise ValueError(f"expected a Stable-Baselines3 model or policy, got {type(model_or_policy).__name__}")
    return policy


def policy_layers(model_or_policy: Any) -> list[str]:
    """The hidden ``nn.Linear`` layers of the policy's actor MLP, in order: the layers recorded by default.

    ``mlp_extractor.policy_net.*`` for on-policy actor-critics (PPO, A2C), ``actor.latent_pi.*`` for SAC,
    ``actor.mu.*`` for TD3/DDPG (its last Linear is the action output, left out)."""
    policy = policy_of(model_or_policy)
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


def layer_names(layers: str | Sequence[str] | None, policy: nn.Module) -> list[str]:
    """``layers`` as a list of module names (one name given as a string is one layer), else the default."""
    if layers is None:
        return policy_layers(policy)
    if isinstance(layers, str):
        return [layers]
    if not isinstance(layers, Sequence) or not all(isinstance(n, str) for n in layers):
        raise TypeError(f"layers must be a module name or a list of them (str), got {layers!r}")
    return list(layers)


def _check_count(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")


def _label(value: Any, where: str) -> int:
    """A row's label as an int; a ValueError saying where it came from if it is not a non-negative int."""
    if isinstance(value, (bool, np.bool_)) or not (
            isinstance(value, numbers.Integral) or isinstance(value, np.ndarray) and value.ndim == 0
            and value.dtype.kind in "iu"):
        raise ValueError(f"{where} is {value!r} ({type(value).__name__}): a label must be a non-negative int")
    label = int(value)
    if not 0 <= label <= MAX_LABEL:
        raise ValueError(f"{where} is {label}: a label must be a non-negative int (at most {MAX_LABEL})")
    return label


def _rng_devices(policy: nn.Module) -> list[int]:
    """The CUDA devices whose generators the policy's sampling draws from (none on the CPU)."""
    return sorted({p.device.index or 0 for p in policy.parameters() if p.device.type == "cuda"})


def record_sb3_activations(
    model: Any,
    layers: str | Sequence[str] | None = None,
    episodes: int = 100,
    seed: int = 0,
    env: Any = None,
    point: Point = "post",
    deterministic: bool = True,
    label_fn: LabelFn | None = None,
    label_names: Sequence[str] | None = None,
    label_key: str = "label",
    max_steps: int = MAX_EPISODE_STEPS,
) -> dict[str, np.ndarray]:
    """Play ``episodes`` episodes of an SB3 ``model`` and record its policy's ``layers`` at each step.

    ``layers``: module names inside ``model.policy`` (one name, or a list; default :func:`policy_layers`), on
    the path the policy's ``predict`` runs (for PPO, ``mlp_extractor.policy_net.*``, not ``value_net``); each
    layer's output is flattened per row (a conv layer's channels × height × width). ``env``: a gymnasium env or
    VecEnv (default the model's own; the VecEnv is seeded with ``seed`` and reset). ``seed`` also seeds the
    policy's sampling (``deterministic=False``; torch's global generator is left as it was), so the same seed
    records the same data.

    A row's label is ``label_fn(obs, info)`` if given, else ``info[label_key]`` where the env gives one
    (the info that came with the observation the policy saw), else 0 (label name ``"none"``). A label is a
    non-negative int; without ``label_names`` it must be below the number of rows recorded (its names are
    ``"0"``, ``"1"``, ...): map larger values to small ones with ``label_fn``.

    Only completed episodes are kept. A VecEnv of ``n`` envs plays ``episodes / n`` of them on each env (the
    first ones each env completes, the first ``episodes % n`` envs one more), so that short episodes are not
    over-represented; ids count env 0's episodes first, then env 1's, ... An episode that runs ``max_steps``
    steps without ending is refused (a ValueError): wrap such an env in a ``gymnasium.wrappers.TimeLimit``.

    Returns the arrays of an activation dataset (see :func:`save_activations`).
    """
    _check_count("episodes", episodes)
    _check_count("max_steps", max_steps)
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**32:
        raise ValueError(f"seed must be an int in [0, 2**32), got {seed!r}")
    if point not in POINTS:
        raise ValueError(f"point must be one of {POINTS}, got {point!r}")
    if not isinstance(deterministic, (bool, np.bool_)):
        raise TypeError(f"deterministic must be a bool, got {type(deterministic).__name__}")
    if label_fn is not None and not callable(label_fn):
        raise TypeError(f"label_fn must be a function (obs, info) -> int, got {type(label_fn).__name__}")
    if isinstance(label_names, np.ndarray):  # a recording's own label_names
        label_names = label_names.tolist()
    if label_names is not None and (isinstance(label_names, str) or not isinstance(label_names, Sequence)
                                    or not all(isinstance(n, str) for n in label_names)):
        raise TypeError(f"label_names must be a list of names (str), got {label_names!r}")
    if not isinstance(label_key, str):
        raise TypeError(f"label_key must be a str, got {type(label_key).__name__}")
    policy = policy_of(model)
    names = layer_names(layers, policy)
    venv = _vec_env(env, model)
    n_envs = venv.num_envs
    quota = [episodes // n_envs + (i < episodes % n_envs) for i in range(n_envs)]  # episodes kept per env
    venv.seed(seed)
    with torch.random.fork_rng(devices=_rng_devices(policy)):
        torch.manual_seed(seed)  # the policy's sampling
        kept, returns, labelled = _play(policy, venv, names, point, deterministic, quota, max_steps,
                                        label_fn, label_key)
    finished = [ep for per_env in kept for ep in per_env]
    rows = [r for ep in finished for r in ep]
    labels = np.array([lab for _, lab in rows], dtype=np.int64)
    if label_names is None:
        if labelled and int(labels.max()) >= len(rows):
            raise ValueError(f"label {int(labels.max())} is not below the {len(rows)} rows recorded: without "
                             "label_names a label is an index 0, 1, ... of its name; map the labels to small ints "
                             "with label_fn, or pass label_names")
        label_names = [str(k) for k in range(int(labels.max()) + 1)] if labelled else [NO_LABEL]
    if int(labels.max()) >= len(label_names):
        raise ValueError(f"label {int(labels.max())} has no name in label_names {list(label_names)}")
    meta = {"source": SB3_SOURCE, "policy": type(policy).__name__, "layers": names, "point": point,
            "episodes": episodes, "seed": seed, "deterministic": bool(deterministic),
            "mean_return": float(np.mean([r for per_env in returns for r in per_env])),
            "n_envs": n_envs, "max_steps": max_steps, "policy_sha256": module_sha256(policy)}
    return {
        "activations": np.stack([a for a, _ in rows]).astype(np.float32),
        "labels": labels,
        "label_names": np.array(list(label_names), dtype=str),
        "episodes": np.concatenate([np.full(len(ep), k, dtype=np.int64) for k, ep in enumerate(finished)]),
        "steps": np.concatenate([np.arange(len(ep), dtype=np.int64) for ep in finished]),
        "returns": np.array([r for per_env in returns for r in per_env], dtype=np.float64),
        "meta": np.array(json.dumps(meta)),
    }


Row = tuple[np.ndarray, int]


def _play(policy: Any, venv: Any, names: list[str], point: Point, deterministic: bool, quota: list[int],
          max_steps: int, label_fn: LabelFn | None,
          label_key: str) -> tuple[list[list[list[Row]]], list[list[float]], bool]:
    """Step ``venv`` until env ``i`` has completed ``quota[i]`` episodes: each env's kept episodes (rows of
    activations and labels), their returns, and whether any row had a label."""
    n_envs = venv.num_envs
    obs = venv.reset()
    infos: list[dict[str, Any]] = [dict(i) for i in getattr(venv, "reset_infos", [{}] * n_envs)]
    if len(infos) != n_envs:
        infos = [{} for _ in range(n_envs)]
    labelled = label_fn is not None or any(label_key in i for i in infos)
    buffers: list[list[Row]] = [[] for _ in range(n_envs)]
    kept: list[list[list[Row]]] = [[] for _ in range(n_envs)]
    returns: list[list[float]] = [[] for _ in range(n_envs)]
    ep_return = np.zeros(n_envs)
    with ActivationRecorder(policy, names, point=point) as rec:  # ValueError on an unknown layer name
        while any(len(kept[i]) < quota[i] for i in range(n_envs)):
            rec.clear()  # so a layer that did not run in this step's predict is noticed, not read stale
            action, _ = policy.predict(obs, deterministic=deterministic)
            acts = _recorded(rec, names, n_envs)
            for i in range(n_envs):
                if len(kept[i]) == quota[i]:  # this env's episodes are all kept: its later ones are not
                    continue
                where = f"step {len(buffers[i])} of env {i}'s episode {len(kept[i])}"
                if label_fn is not None:
                    label = _label(label_fn(_env_row(obs, i), infos[i]), f"label_fn(obs, info) at {where}")
                elif label_key in infos[i]:
                    label = _label(infos[i][label_key], f"info[{label_key!r}] at {where}")
                else:
                    label = 0
                buffers[i].append((acts[i], label))
            obs, rewards, dones, step_infos = venv.step(action)
            ep_return += rewards
            for i in range(n_envs):
                info = dict(step_infos[i])
                if dones[i]:
                    if len(kept[i]) < quota[i]:
                        kept[i].append(buffers[i])
                        returns[i].append(float(ep_return[i]))
                    buffers[i], ep_return[i] = [], 0.0
                    # the next observation is the new episode's first: its info is the reset's
                    resets = getattr(venv, "reset_infos", None)
                    info = dict(resets[i]) if resets is not None and i < len(resets) else {}
                elif len(buffers[i]) >= max_steps:
                    raise ValueError(f"env {i}'s episode {len(kept[i])} ran {max_steps} steps without ending "
                                     f"(max_steps={max_steps}): pass a larger max_steps, or wrap the env in a "
                                     "gymnasium.wrappers.TimeLimit")
                infos[i] = info
                labelled = labelled or label_key in info
    return kept, returns, labelled


def _recorded(rec: ActivationRecorder, names: list[str], rows: int) -> np.ndarray:
    """This step's activations (rows × D, each layer's output flattened per row); a ValueError naming a layer
    the policy did not run, or one whose output does not have a row per env."""
    missing = [n for n in names if not rec.calls(n)]
    if missing:
        raise ValueError(f"layer(s) {missing} did not run in the policy's predict (a value-function layer?); "
                         "record the actor's layers")
    outs = {n: rec.get(n) for n in names}
    odd = {n: tuple(o.shape) for n, o in outs.items() if o.ndim < 1 or o.shape[0] != rows}
    if odd:
        raise ValueError(f"layer(s) {list(odd)} gave outputs of shape {list(odd.values())}, not one row for each "
                         f"of the {rows} env(s); record layers whose output has a row per observation")
    return torch.cat([o.reshape(rows, -1) for o in outs.values()], dim=1).numpy()


def _env_row(obs: Any, i: int) -> Any:
    if isinstance(obs, dict):
        return {k: v[i] for k, v in obs.items()}
    return obs[i]


DATASET_REQUIRED = ("activations", "episodes")  # what train_vae reads
INT_ROWS = ("episodes", "labels", "steps")  # 1-D integer arrays with a value per row


def dataset_problem(dataset: Any) -> str | None:
    """What keeps ``dataset`` from being an activation dataset, in one line, or None. An activation dataset:
    ``activations`` (N × D numbers, N ≥ 1, finite) and ``episodes`` (N ints); optionally ``labels`` and
    ``steps`` (N non-negative ints), ``label_names`` (strings), ``meta`` (a JSON object as a string); any
    other key a numeric or string array (never an object array)."""
    if not isinstance(dataset, Mapping):
        return f"dataset must be a dict of arrays, got {type(dataset).__name__}"
    missing = [k for k in DATASET_REQUIRED if k not in dataset]
    if missing:
        return f"dataset has no {', '.join(repr(k) for k in missing)} array"
    arrays = {}
    for key, value in dataset.items():
        if not isinstance(key, str):
            return f"dataset key {key!r} is not a str"
        try:
            a = np.asarray(value)
        except (TypeError, ValueError) as exc:  # ragged lists
            return f"dataset[{key!r}] is not an array ({str(exc).splitlines()[0][:120]})"
        if a.dtype.kind not in "biufUS":
            return f"dataset[{key!r}] is an array of {a.dtype} (objects?): save numbers or strings only"
        arrays[key] = a
    acts = arrays["activations"]
    if acts.ndim != 2 or acts.shape[0] < 1 or acts.shape[1] < 1 or acts.dtype.kind not in "iuf":
        return f"dataset['activations'] must be N x D numbers, got shape {acts.shape} of {acts.dtype}"
    if not np.isfinite(acts).all():
        return "dataset['activations'] holds NaN or inf"
    for key in INT_ROWS:
        if key in arrays:
            a = arrays[key]
            if a.shape != (len(acts),) or a.dtype.kind not in "iu":
                return f"dataset[{key!r}] must be {len(acts)} ints (one a row), got shape {a.shape} of {a.dtype}"
            if key != "episodes" and len(a) and a.min() < 0:
                return f"dataset[{key!r}] holds {int(a.min())}: expected non-negative ints"
    if "label_names" in arrays and (arrays["label_names"].ndim != 1 or arrays["label_names"].dtype.kind not in "US"):
        return f"dataset['label_names'] must be a list of strings, got {arrays['label_names'].dtype}"
    if "labels" in arrays and "label_names" in arrays and len(acts) and \
            int(arrays["labels"].max()) >= len(arrays["label_names"]):
        return f"label {int(arrays['labels'].max())} has no name in dataset['label_names']"
    if "meta" in arrays:
        try:
            meta = json.loads(str(arrays["meta"])) if arrays["meta"].ndim == 0 else None
        except ValueError:
            meta = None
        if not isinstance(meta, dict):
            return "dataset['meta'] must be a JSON object as a string (np.array(json.dumps(meta)))"
    return None


def save_activations(path: str | Path, dataset: Mapping[str, np.ndarray]) -> None:
    """Write a recorded dataset as an ``activations.npz`` (atomically, numbers and strings only: a file
    ``numpy.load(allow_pickle=False)`` reads).

    Raises:
        TypeError: ``dataset`` is not a dict of arrays.
        ValueError: it is not an activation dataset (:func:`dataset_problem` says why).
        UsageError: ``path`` exists (it is never replaced).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a file name (str or Path), got {type(path).__name__}")
    if not isinstance(dataset, Mapping):
        raise TypeError(f"dataset must be a dict of arrays, got {type(dataset).__name__}")
    problem = dataset_problem(dataset)
    if problem is not None:
        raise ValueError(problem)
    if os.path.lexists(path):
        raise UsageError(f"{path} exists; save_activations never replaces a file: remove it or choose another path")
    atomic_savez(path, exclusive=True, **{k: np.asarray(v) for k, v in dataset.items()})


def recording_meta(recording: Any) -> dict[str, Any]:
    """The settings of a recording: a dataset's ``meta``, a ``meta`` dict itself, or a VAE info's recording."""
    if isinstance(recording, VaeInfo):
        return {**(recording.recording or {}), "point": recording.recorded_point()}
    if isinstance(recording, Mapping) and "meta" in recording:
        try:
            meta = json.loads(str(np.asarray(recording["meta"])))
        except ValueError:
            meta = None
        if not isinstance(meta, dict):
            raise ValueError("recording['meta'] is not a JSON object: pass what record_sb3_activations returned")
        return meta
    if isinstance(recording, Mapping):
        return dict(recording)
    raise TypeError(f"recording must be a recorded dataset, its meta or a VaeInfo, got {type(recording).__name__}")

"""The activation dataset ``collect-activations`` writes: the driver that records it (the FE run on every
driven step) and its checked reading back (``load_dataset``) as an :class:`ActivationDataset`, with its
label names and how it was recorded."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from introspect.behaviours.io import behaviours_file
from introspect.behaviours.networks import ReactiveNet
from introspect.env import BEHAVIOURS
from introspect.env.runner import Driver, EpisodeResult
from introspect.env.seeds import EpisodeSeed
from introspect.errors import UsageError
from introspect.fileio import claim_outputs
from introspect.introspection.config import ENCODER_POINT
from introspect.loading import safe_np_load


class RecordingDriver:
    """Wraps the driver of the recorded episodes; runs the feature network on each step's (noisy)
    network input, so the recorder's hooks see every driven step."""

    def __init__(self, inner: Driver, net: ReactiveNet):
        self.inner, self.net = inner, net
        self.gripper, self.decides_after_timeout = inner.gripper, inner.decides_after_timeout
        self.labels: list[int] = []
        self.episode_ids: list[int] = []
        self.steps: list[int] = []
        self.episode = -1

    def start_episode(self, seed: EpisodeSeed) -> None:
        self.episode += 1
        self.step = 0
        self.inner.start_episode(seed)

    def start_phase(self, phase: int, net_input: np.ndarray) -> None:
        self.inner.start_phase(phase, net_input)

    def command(self, phase: int, net_input: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            self.net.features(torch.from_numpy(net_input).unsqueeze(0))  # the recorder keeps fc1, fc2 (1 row)
        self.labels.append(phase)
        self.episode_ids.append(self.episode)
        self.steps.append(self.step)
        self.step += 1
        return self.inner.command(phase, net_input, obs, goal)

    def end_phase(self, phase: int, completed: bool) -> None:
        self.inner.end_phase(phase, completed)

    def end_episode(self, result: EpisodeResult) -> None:
        self.inner.end_episode(result)


def claim_dataset_output(out: str | Path, behaviours: str | Path | None = None) -> None:
    """collect-activations writes one new file: refuse an existing one, a bad name, an unwritable folder."""
    out = Path(out)
    if os.path.lexists(out):
        raise UsageError(f"{out} exists; remove it or choose another --out")
    beh = None
    if behaviours is not None:
        beh = behaviours_file(behaviours)
    claim_outputs({"dataset": out}, {"behaviours": beh})


@dataclass(frozen=True, eq=False)  # eq=False: arrays do not compare to one bool
class ActivationDataset:
    """An activation dataset as :func:`load_dataset` reads it, checked: one row per recorded step."""

    activations: np.ndarray  # N × D numbers, finite (the FE's 256: fc1 ⊕ fc2)
    labels: np.ndarray | None  # N ints, each an index into ``label_names`` (None: unlabelled, as a VAE needs none)
    episodes: np.ndarray  # N ints: the episode of each row (at least 2 episodes)
    steps: np.ndarray | None  # each row's step in its episode, as the file holds it; None if it has none
    label_names: tuple[str, ...]  # what each label means
    meta: dict[str, Any]  # how it was recorded (episodes, noise, seed, point, driver...), ``{}`` if unknown
    other: dict[str, np.ndarray] = field(default_factory=dict)  # the file's other arrays, by key

    @property
    def point(self) -> str:
        """Where the activations were recorded (one of ``POINTS``; a dataset that does not say predates the
        choice: ``ENCODER_POINT``)."""
        return self.meta.get("point", ENCODER_POINT)


DATASET_KEYS = ("activations", "labels", "episodes", "steps", "label_names", "meta")  # the fields' arrays


def load_dataset(path: str | Path) -> ActivationDataset:
    """Load an activation dataset and check it (a UsageError says what is wrong with it).

    Args:
        path: an ``.npz`` written by ``collect-activations`` (the FE's N × 256 activations, a behaviour
            label 0, 1, 2 per row) or by ``save_activations`` (any network's N × D activations, with or
            without the labels its ``label_names`` name): an episode id per row (and an integer label, if
            any), at least 2 episodes, every value finite.

    Returns:
        The dataset: its arrays (``activations``, ``labels``, ``episodes``, ``steps``), what its labels
        mean and how it was recorded.
    """
    data = safe_np_load(path, "activation dataset")
    for key in ("activations", "episodes"):
        if key not in data:
            raise UsageError(f"activation dataset {path} has no '{key}' array")
    acts, episodes = data["activations"], data["episodes"]
    labels = data.get("labels")  # what t-SNE colours by; a VAE needs none
    if acts.ndim != 2 or acts.shape[1] < 1 or acts.dtype.kind not in "fiu":
        raise UsageError(f"activation dataset {path}: expected numeric activations N×D, got {acts.shape} "
                         f"{acts.dtype}")
    if episodes.ndim != 1 or len(episodes) != len(acts):
        raise UsageError(f"activation dataset {path}: expected {len(acts)} episode ids (1-D), got shape "
                         f"{episodes.shape}")
    if labels is not None and (labels.ndim != 1 or len(labels) != len(acts)):
        raise UsageError(f"activation dataset {path}: expected {len(acts)} labels (1-D), got shape {labels.shape}")
    if episodes.dtype.kind not in "iu":
        raise UsageError(f"activation dataset {path}: episode ids must be integers, got {episodes.dtype}")
    if len(np.unique(episodes)) < 2:
        raise UsageError(f"activation dataset {path} holds fewer than 2 episodes: cannot split by episode")
    if not np.isfinite(acts).all():
        raise UsageError(f"activation dataset {path} holds NaN or inf")
    names = _label_names(data)
    if labels is not None and (labels.dtype.kind not in "iu" or labels.min() < 0 or labels.max() >= len(names)):
        raise UsageError(f"activation dataset {path}: labels must be integers from 0 to {len(names) - 1} "
                         f"({', '.join(names)})")
    return ActivationDataset(activations=acts, labels=labels, episodes=episodes, steps=data.get("steps"),
                             label_names=tuple(names), meta=_recording_meta(data),
                             other={k: v for k, v in data.items() if k not in DATASET_KEYS})


def _label_names(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """What each label means: the file's ``label_names``, or the behaviours of a recording that does not say
    (approach, grasp, retract)."""
    names = arrays.get("label_names")
    if names is None or np.asarray(names).ndim != 1 or len(names) == 0:
        return list(BEHAVIOURS)
    return [str(n) for n in np.asarray(names)]


def _recording_meta(arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """How the dataset was recorded: the file's ``meta`` (a JSON object), ``{}`` if unknown."""
    try:
        meta = json.loads(str(arrays["meta"]))
    except (KeyError, ValueError, AttributeError):
        return {}
    return meta if isinstance(meta, dict) else {}

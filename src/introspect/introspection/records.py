"""The introspection stage's records, defined once: what :func:`~.vae.vae_health` and
:func:`~.separation.separation_scores` measure, the VAE's info file (``vae.json``, written by
``train-vae``) and the t-SNE job's result (the ``.json`` beside its figure). The jobs write them with
``to_json(keep_nan=True)`` (the files' bytes are those of the dicts they were before) and the sweep's
summary embeds them.

They are open records: the files they read may come from an earlier version of this code, which lacked
a key or named one differently, so every field may be missing (None, and then left out of the JSON) and
keys a record does not know are kept in ``other`` and written back as read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from introspect.introspection.recorder import ENCODER_POINT
from introspect.records import REST, JSONRecord, optional_field


@dataclass(frozen=True)
class VaeHealth(JSONRecord):
    """Is a VAE's latent informative? Measured on its validation rows, without sampling
    (:func:`~.vae.vae_health`)."""

    rows: Optional[int] = optional_field()
    latent: Optional[int] = optional_field()
    active_units: Optional[int] = optional_field()  # latent dims whose Var E[z|x] exceeds ``threshold``
    threshold: Optional[float] = optional_field()
    collapsed: Optional[bool] = optional_field()
    collapsed_below: Optional[int] = optional_field()  # the collapse rule when it was trained
    kl_per_dim: Optional[list[Optional[float]]] = optional_field()
    kl_total: Optional[float] = optional_field()
    var_mu_per_dim: Optional[list[Optional[float]]] = optional_field()
    mean_abs_mu: Optional[float] = optional_field()
    recon_r2: Optional[float] = optional_field()
    standardized: Optional[bool] = optional_field()
    standardize: Optional[bool] = optional_field()  # an older record's name of ``standardized``
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)


@dataclass(frozen=True)
class SeparationScores(JSONRecord):
    """How well behaviours separate in one representation (:func:`~.separation.separation_scores`)."""

    knn_accuracy: Optional[float] = optional_field()
    knn_accuracy_std: Optional[float] = optional_field()
    knn_k: Optional[int] = optional_field()
    cv_folds: Optional[int] = optional_field()
    silhouette: Optional[float] = optional_field()
    silhouette_rows: Optional[int] = optional_field()
    chance: Optional[float] = optional_field()  # the largest behaviour's share
    n_rows: Optional[int] = optional_field()
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)


@dataclass(frozen=True)
class TsneResult(JSONRecord):
    """Experiment 1: what the t-SNE job records beside its figure. ``png``: the figure's file name, beside
    the record (the sweep's summary puts its path in the sweep folder there)."""

    png: Optional[str] = optional_field()
    rows: Optional[int] = optional_field()  # validation rows
    split_seed: Optional[int] = optional_field()
    latent: Optional[SeparationScores] = optional_field()
    raw_activations: Optional[SeparationScores] = optional_field()
    health: Optional[VaeHealth] = optional_field()
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)


@dataclass(frozen=True)
class VaeInfo(JSONRecord):
    """The VAE's info file: what the readouts and the t-SNE need to know about it. Where its inputs were
    recorded (``point``), which file exactly (``data``, ``data_sha256``), its validation split
    (``split_seed``, ``val_fraction``), the recording's settings as the dataset states them (``{}`` if it
    states none), the training config (``asdict(VAEConfig)``: a dict, since a config written by another
    version may hold other fields) and the health on the validation rows."""

    point: Optional[str] = optional_field()
    data: Optional[str] = optional_field()
    data_sha256: Optional[str] = optional_field()
    split_seed: Optional[int] = optional_field()
    val_fraction: Optional[float] = optional_field()
    recording: Optional[dict[str, Any]] = optional_field()
    config: Optional[dict[str, Any]] = optional_field()
    health: Optional[VaeHealth] = optional_field()
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)

    def recorded_point(self) -> str:
        """Where the VAE's training activations were recorded; an info file that does not say predates the
        choice, when every recording was made at :data:`~.recorder.ENCODER_POINT`."""
        return self.point if self.point is not None else ENCODER_POINT

    def recorded_split(self) -> tuple[Any, Any]:
        """The validation split as recorded, ``(seed, fraction)``: the info file's own keys, else its
        config's; None where neither says. The values as read: the caller checks them."""
        cfg = self.config or {}
        seed = self.split_seed if self.split_seed is not None else cfg.get("seed")
        fraction = self.val_fraction if self.val_fraction is not None else cfg.get("val_fraction")
        return seed, fraction

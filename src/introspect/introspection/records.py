"""The introspection stage's records, defined once: what :func:`~.health.vae_health` and
:func:`~.separation.separation_scores` measure, the VAE's info file (``vae.json``, written by
``train-vae``) and the t-SNE job's result (the ``.json`` beside its figure). The jobs write them with
``to_json(keep_nan=True)`` (the files' bytes are those of the dicts they were before) and the sweep's
summary embeds them.

They are open records: the files they read may come from an earlier version of this code, which lacked
a key or named one differently, so every field may be missing (None, and then left out of the JSON) and
keys a record does not know are kept in ``other`` and written back as read.

:class:`EpochLog` is one epoch of VAE training (a row of the loss log and of a checkpoint's history).

What ``collect_activations`` and ``train_vae_job`` return (:class:`RecordingResult`,
:class:`VaeTrainingResult`) is no file: the command line prints it (``to_json(keep_nan=True)``, ``--json``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from introspect.env.options import GYMNASIUM, EnvOptions
from introspect.errors import UsageError
from introspect.introspection.config import ENCODER_POINT
from introspect.records import REST, JSONRecord, optional_field


@dataclass(frozen=True)
class VaeHealth(JSONRecord):
    """Is a VAE's latent informative? Measured on its validation rows, without sampling
    (:func:`~.health.vae_health`)."""

    rows: int | None = optional_field()
    latent: int | None = optional_field()
    active_units: int | None = optional_field()  # latent dims whose Var E[z|x] exceeds ``threshold``
    threshold: float | None = optional_field()
    collapsed: bool | None = optional_field()
    collapsed_below: int | None = optional_field()  # the collapse rule when it was trained
    kl_per_dim: list[float | None] | None = optional_field()
    kl_total: float | None = optional_field()
    var_mu_per_dim: list[float | None] | None = optional_field()
    mean_abs_mu: float | None = optional_field()
    recon_r2: float | None = optional_field()
    standardized: bool | None = optional_field()
    standardize: bool | None = optional_field()  # an older record's name of ``standardized``
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)

    def problem(self) -> str | None:
        """Why these numbers cannot be a VAE's health (active units outside [0, latent], a non-finite or
        impossible R² or KL), in one line, or None."""
        if self.latent is not None and not (isinstance(self.latent, int) and self.latent >= 1):
            return f"latent {self.latent!r} is not a positive count"
        au = self.active_units
        if au is not None and not (isinstance(au, int) and 0 <= au <= (self.latent or au)):
            return f"active units {au!r} is not a count in [0, {self.latent or 'latent'}]"
        r2 = self.recon_r2
        if r2 is not None and not (isinstance(r2, (int, float)) and math.isfinite(r2) and r2 <= 1):
            return f"reconstruction R² {r2!r} is not a finite number at most 1"
        kl = self.kl_total
        if kl is not None and not (isinstance(kl, (int, float)) and math.isfinite(kl) and kl >= 0):
            return f"total KL {kl!r} is not a finite number at least 0"
        return None

    def __str__(self) -> str:
        """One short line: what a reader checks first (the per-dimension lists are in the record)."""
        parts = [f"{self.active_units}/{self.latent} active units" if self.active_units is not None else None,
                 f"KL {self.kl_total:.3g} nats" if self.kl_total is not None else None,
                 f"reconstruction R² {self.recon_r2:.3f}" if self.recon_r2 is not None else None,
                 f"on {self.rows} validation rows" if self.rows is not None else None,
                 "collapsed" if self.collapsed else None]
        return "VaeHealth(" + ", ".join(p for p in parts if p) + ")"


@dataclass(frozen=True)
class SeparationScores(JSONRecord):
    """How well behaviours separate in one representation (:func:`~.separation.separation_scores`)."""

    knn_accuracy: float | None = optional_field()
    knn_accuracy_std: float | None = optional_field()
    knn_k: int | None = optional_field()
    cv_folds: int | None = optional_field()
    silhouette: float | None = optional_field()
    silhouette_rows: int | None = optional_field()
    chance: float | None = optional_field()  # the largest behaviour's share
    n_rows: int | None = optional_field()
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)


@dataclass(frozen=True)
class TsneResult(JSONRecord):
    """Experiment 1: what the t-SNE job records beside its figure. ``png``: the figure's file name, beside
    the record (the sweep's summary puts its path in the sweep folder there)."""

    png: str | None = optional_field()
    rows: int | None = optional_field()  # validation rows
    split_seed: int | None = optional_field()
    latent: SeparationScores | None = optional_field()
    raw_activations: SeparationScores | None = optional_field()
    health: VaeHealth | None = optional_field()
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)


@dataclass(frozen=True)
class VaeInfo(JSONRecord):
    """The VAE's info file: what the readouts and the t-SNE need to know about it. Where its inputs were
    recorded (``point``), which file exactly (``data``, ``data_sha256``), its validation split
    (``split_seed``, ``val_fraction``), the recording's settings as the dataset states them (``{}`` if it
    states none), the training config (``asdict(VAEConfig)``: a dict, since a config written by another
    version may hold other fields) and the health on the validation rows. ``vae_sha256``: the sha256 of the
    VAE file it describes; ``behaviours_sha256``: the recording's, of the behaviours whose activations it
    holds (:func:`~.io.behaviours_sha256`). None in an info file written before they were recorded."""

    point: str | None = optional_field()
    data: str | None = optional_field()
    data_sha256: str | None = optional_field()
    vae_sha256: str | None = optional_field()
    behaviours_sha256: str | None = optional_field()
    split_seed: int | None = optional_field()
    val_fraction: float | None = optional_field()
    recording: dict[str, Any] | None = optional_field()
    config: dict[str, Any] | None = optional_field()
    health: VaeHealth | None = optional_field()
    other: dict[str, Any] = field(default_factory=dict, metadata=REST)

    def recorded_point(self) -> str:
        """Where the VAE's training activations were recorded; an info file that does not say predates the
        choice, when every recording was made at :data:`~.recorder.ENCODER_POINT`."""
        return self.point if self.point is not None else ENCODER_POINT

    def recorded_env(self) -> EnvOptions:
        """The environment its training activations were recorded in; a recording that does not say
        predates the choice, when every recording was made in Gymnasium's."""
        rec = self.recording or {}
        try:
            return EnvOptions(rec.get("goal", GYMNASIUM.goal), rec.get("block_yaw", GYMNASIUM.block_yaw))
        except ValueError as exc:
            raise UsageError(f"VAE info: its recording's environment: {exc}") from None

    def recorded_split(self) -> tuple[Any, Any]:
        """The validation split as recorded, ``(seed, fraction)``: the info file's own keys, else its
        config's; None where neither says. The values as read: the caller checks them."""
        cfg = self.config or {}
        seed = self.split_seed if self.split_seed is not None else cfg.get("seed")
        fraction = self.val_fraction if self.val_fraction is not None else cfg.get("val_fraction")
        return seed, fraction


@dataclass(frozen=True)
class RecordingResult(JSONRecord):
    """What ``collect_activations`` recorded: its rows, episodes, their driver and success rate, the rows of
    each behaviour, and the dataset file (``collect-activations --json``)."""

    rows: int
    episodes: int
    driver: str
    success: float  # the share of recorded episodes that succeeded
    per_label: dict[str, int]  # rows by behaviour
    out: str


@dataclass(frozen=True)
class VaeTrainingResult(JSONRecord):
    """What ``train_vae_job`` trained (``train-vae --json``): the VAE file, its epochs, the best one (whose
    weights it holds) and the first one's validation loss, the config, and its health on the validation
    rows (its active units, R² and collapse repeated at the top)."""

    out: str
    epochs: int
    best_epoch: int
    best_val_loss: float
    first_val_loss: float
    config: dict[str, Any]  # ``asdict(VAEConfig)``
    active_units: int | None
    recon_r2: float | None
    collapsed: bool | None
    health: VaeHealth


@dataclass(frozen=True)
class EpochLog:
    """One epoch of VAE training (a row of the loss log): its number, from 1, and its mean loss per row."""

    epoch: int
    train_loss: float
    val_loss: float

    def to_checkpoint(self) -> dict[str, float]:
        """The row in a checkpoint's ``history``: plain numbers, for ``torch.load(weights_only=True)``."""
        return asdict(self)

    @classmethod
    def from_checkpoint(cls, row: Mapping[str, Any]) -> EpochLog:
        """A row of a checkpoint's ``history`` (checked by :func:`~.checkpoint.checkpoint_problem`)."""
        return cls(epoch=int(row["epoch"]), train_loss=float(row["train_loss"]), val_loss=float(row["val_loss"]))

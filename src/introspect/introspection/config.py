"""The introspection stage's configs (protocol §6-7): the recording, the VAE and experiment 1's t-SNE.
Torch-free, so that ``--help`` reads them at once."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Literal

from introspect.options import Config, episodes_option, flag_of, lr_option, noise_option, option, seed_option
from introspect.protocol import LATENT, RECORDED_EPISODES, VAE_EPOCHS

Point = Literal["pre", "post"]
# after the layer's activation function (what the encoder reads) or before it
POINTS: tuple[Point, ...] = ("post", "pre")
# where the encoder's inputs are recorded (what the readouts feed it): a recording's default, and the point
# of a recording or a VAE whose record predates the choice
ENCODER_POINT: Point = POINTS[0]

RECORDING_DRIVERS = ("behaviours", "expert")  # who drives the recorded episodes
MAX_RECORDED_EPISODES = 1_000_000  # activations are kept in memory: ~40 kB per episode (40 GB here)


@dataclass
class RecordingConfig(Config):
    """The recorded episodes: the options of ``introspect collect-activations``, one field each."""

    episodes: int = episodes_option(RECORDED_EPISODES, "recorded episodes (the paper's 2000)",
                                    high=MAX_RECORDED_EPISODES, why="activations are kept in memory, ~40 kB an episode")
    noise: float = noise_option("observation noise level in [0, 1]")
    seed: int = seed_option(0, "run seed")
    point: str = option(ENCODER_POINT, "record after the ELU (what the encoder reads) or before it", choices=POINTS)
    driver: str = option("behaviours", "who drives the recorded episodes: the learned heads in the fixed order, "
                         "sampled (the reference's code) or the expert (the paper's text)", choices=RECORDING_DRIVERS,
                         label="recording driver")


KL_REDUCTIONS = ("sum", "mean", "batchmean")
MAX_EPOCHS = 1_000_000
# Config fields a resumed run may change. A checkpoint at epoch k continues to any --epochs >= k exactly as a
# fresh run of that many epochs goes (nothing before the last epoch depends on the count: no schedule, the
# best epoch is a running minimum), so more epochs continue the same run.
RESUMABLE_FIELDS = ("epochs",)


@dataclass
class VAEConfig(Config):
    """How the VAE trains: the options of ``introspect train-vae``, one field each."""

    lr: float = lr_option(1e-3, "Adam learning rate (paper)")
    batch_size: int = option(128, "minibatch size (paper)", low=1, high=10**7)
    epochs: int = option(VAE_EPOCHS, "passes over the training split (paper)", low=1, high=MAX_EPOCHS,
                         why="far beyond any useful VAE training")
    val_fraction: float = option(0.2, "share of *episodes* held out for validation (paper: 80/20)", low=0.01,
                                 high=0.99)
    seed: int = seed_option(0, "seed of init (torch.manual_seed), episode split, shuffling and sampling")
    latent: int = option(LATENT, f"latent size (paper); the architecture check expects {LATENT}", low=1,
                         high=10**4, why="a latent this wide summarises nothing", cli=False)
    kl_reduction: str = option("sum", "sum: MSE and KL summed per row, batch-averaged (the reference's ELBO)",
                               choices=KL_REDUCTIONS)
    standardize: bool = option(True, "train on raw activations (an ablation: the posterior collapses, 0 active "
                               "units)", flag="--no-standardize")
    std_floor: float = option(0.1, "a dim's std is at least this fraction of the median std (dead units stay "
                              "tame)", low=1e-3, high=10.0, why="a floor above the median std would flatten every "
                              "dimension's scale")
    max_grad_norm: float = option(500.0, "gradient-norm clip of each step (not the paper's): ten times a healthy "
                                  "step's norm, it only stops a rare exploding step", above=0.0)

    def resume_mismatch(self, saved: Mapping[str, Any]) -> list[str]:
        """The fields this run differs in from the config a checkpoint was started with (``saved``, as
        ``asdict``), each as ``--flag (saved A, now B)``: every field but :data:`RESUMABLE_FIELDS`; one the
        checkpoint does not record (it predates the field) is not compared."""
        return [f"{flag_of(VAEConfig, f.name)} (saved {saved[f.name]!r}, now {getattr(self, f.name)!r})"
                for f in fields(self) if f.name not in RESUMABLE_FIELDS and f.name in saved
                and saved[f.name] != getattr(self, f.name)]


VAE_DEFAULTS = VAEConfig()  # the split of a VAE whose info file does not say: the config's defaults
MIN_TSNE_POINTS = 10  # t-SNE (its perplexity must stay below the number of points) and 5-NN scores need a few
MAX_POINTS = 1_000_000


@dataclass
class TsneConfig(Config):
    """Experiment 1's t-SNE: the options of ``introspect tsne``, one field each."""

    seed: int | None = seed_option(None, "the VAE's --seed (its validation split; default: read from the VAE's "
                                   ".json, else 0)")
    max_points: int = option(3000, f"points embedded by t-SNE (at least {MIN_TSNE_POINTS})", low=MIN_TSNE_POINTS,
                             high=MAX_POINTS, why="t-SNE is quadratic in memory")
    val_fraction: float | None = option(None, "the VAE's validation fraction (default: from its .json, else "
                                        f"{VAE_DEFAULTS.val_fraction})", cli=False)

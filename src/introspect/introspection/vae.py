"""The paper's VAE over the feature net's 256 activations, its config and its loss (its trainer:
``vae_training.py``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from introspect.behaviours.networks import ACTIVATION_DIM
from introspect.introspection.config import KL_REDUCTIONS
from introspect.loading import state_dict_problem
from introspect.protocol import LATENT

INPUT_DIM = ACTIVATION_DIM  # the activation vector: FE fc1 (128) ⊕ fc2 (128), post-ELU
N_PARAMETERS = 327_812  # total parameters of the paper's architecture
# log sigma^2 of q(z|x) is at most this (not the paper's): sigma^2 <= 148, far wider than the N(0, 1) prior, so a
# healthy VAE never gets there (ours end in [-7.2, 0.7]); without it one outlier row's logvar of 17.8 sampled
# z ~ 7 000 sigma and sent the paper preset's 10 %-noise VAE to NaN (exp overflows past 88).
LOGVAR_MAX = 5.0
SCALER_KEYS = ("input_mean", "input_std")  # buffers: the standardisation, stored inside the VAE file


class VAE(nn.Module):
    """Encoder 256→400→128 (ELU) → mean, log-variance (50 each); decoder 50→128→400→256.

    Inputs are standardised first with the buffers ``input_mean``/``input_std`` (the training
    split's statistics, saved in the state dict, so every user of the encoder feeds the scale it
    learned on; identity when trained with ``standardize=False``). The decoder reconstructs the
    *standardised* input and has no output activation (the reference ends in an ELU, which
    cannot reach standardised values below -1).
    """

    def __init__(self, input_dim: int = INPUT_DIM, latent: int = LATENT) -> None:
        super().__init__()
        self.input_dim = input_dim
        self.latent = latent
        self.enc1 = nn.Linear(input_dim, 400)
        self.enc2 = nn.Linear(400, 128)
        self.mean = nn.Linear(128, latent)
        self.logvar = nn.Linear(128, latent)
        self.dec1 = nn.Linear(latent, 128)
        self.dec2 = nn.Linear(128, 400)
        self.dec3 = nn.Linear(400, input_dim)
        self.input_mean: torch.Tensor  # buffers: the encoder's input statistics travel in the state dict
        self.input_std: torch.Tensor
        self.register_buffer("input_mean", torch.zeros(input_dim))
        self.register_buffer("input_std", torch.ones(input_dim))

    def scale(self, x: torch.Tensor) -> torch.Tensor:
        """The input as the encoder sees it: ``(x - input_mean) / input_std``."""
        return (x - self.input_mean) / self.input_std

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``(mu, logvar)`` of q(z|x) for raw activations ``x`` (``[..., input_dim]``, finite).

        Raises:
            TypeError: ``x`` is not a float32 tensor.
            ValueError: its last dimension is not ``input_dim``, or it holds NaN or inf.
        """
        _check_input(self, x, "x")
        return self.encode_scaled(self.scale(x))

    def encode_scaled(self, xs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``encode`` for an input already standardised with :meth:`scale`."""
        h = F.elu(self.enc2(F.elu(self.enc1(xs))))
        return self.mean(h), self.logvar(h).clamp(max=LOGVAR_MAX)

    @staticmethod
    def reparameterize(
        mu: torch.Tensor, logvar: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """z = mu + sigma * eps; ``generator`` makes the noise reproducible."""
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype, device=mu.device)
        return mu + torch.exp(0.5 * logvar) * eps

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Decode latent vectors.

        Args:
            z: latent vectors, ``[..., latent]``.

        Returns:
            The reconstruction in the standardised input space, ``[..., input_dim]``.
        """
        return self.dec3(F.elu(self.dec2(F.elu(self.dec1(z)))))

    def forward(
        self, xs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return ``(recon, mu, logvar)`` for a *standardised* input ``xs = scale(x)``; recon
        (of ``xs``) is decoded from a sample of q(z|x)."""
        mu, logvar = self.encode_scaled(xs)
        return self.decode(self.reparameterize(mu, logvar, generator)), mu, logvar


def _check_input(vae: VAE, x: object, name: str) -> None:
    """Refuse what the encoder cannot read: not a float tensor, not ``[..., input_dim]``, NaN or inf."""
    if not isinstance(x, torch.Tensor) or x.dtype != torch.float32:
        what = f"a {x.dtype} tensor" if isinstance(x, torch.Tensor) else f"a {type(x).__name__}"
        raise TypeError(f"{name} must be a torch.float32 tensor of raw activations (the VAE's weights are float32; "
                        f"x.float() converts), got {what}")
    if x.ndim < 1 or x.shape[-1] != vae.input_dim:
        raise ValueError(f"{name} must have {vae.input_dim} columns (the VAE's input_dim), got shape {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} holds NaN or inf")


def input_statistics(x: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std of ``x`` (N×D); each std is at least ``floor`` × the median std.

    The floor keeps a dimension that barely varies (a dead unit) from being blown up into
    noise; a zero median (all dims constant) falls back to a std of 1.
    """
    x = np.asarray(x, dtype=np.float64)
    mean, std = x.mean(axis=0), x.std(axis=0)
    med = float(np.median(std))
    std = np.maximum(std, floor * med) if med > 0 else np.ones_like(std)
    return mean.astype(np.float32), std.astype(np.float32)


def vae_loss(
    x: torch.Tensor,
    recon: torch.Tensor,
    mu: torch.Tensor,
    logvar: torch.Tensor,
    kl_reduction: str = "sum",
) -> torch.Tensor:
    """MSE(x, recon) + KL(q(z|x) || N(0, I)).

    ``"sum"`` (default): both MSE and KL summed over their dims and averaged over the
    batch, the standard ELBO and the reduction of the authors' code (both terms summed).

    Otherwise MSE is the mean over every element (batch x 256), ``F.mse_loss``'s default. KL, by
    default (``"mean"``), is likewise the mean over every element (batch x latent), so both
    terms are per-element averages. ``"batchmean"`` sums KL over the latent dims and averages
    over the batch: next to a per-element MSE that weights KL 256x more than reconstruction
    and, on ELU-activation-like data, the posterior collapses (no latent dim carries
    information, every ``z`` sample is noise), so it is not the default.
    """
    kl_el = -0.5 * (1 + logvar - mu.pow(2) - logvar.exp())
    if kl_reduction == "sum":
        return (recon - x).pow(2).sum(dim=-1).mean() + kl_el.sum(dim=-1).mean()
    mse = F.mse_loss(recon, x, reduction="mean")
    if kl_reduction == "mean":
        kl = kl_el.mean()
    elif kl_reduction == "batchmean":
        kl = kl_el.sum(dim=-1).mean()
    else:
        raise ValueError(f"kl_reduction must be one of {KL_REDUCTIONS}, got {kl_reduction!r}")
    return mse + kl


def _state_dict_sizes(state_dict: Mapping[str, Any]) -> tuple[int, int]:
    """(input_dim, latent) of the VAE a state dict holds; the defaults where it does not say."""
    enc1, mean = state_dict.get("enc1.weight"), state_dict.get("mean.weight")
    input_dim = enc1.shape[1] if isinstance(enc1, torch.Tensor) and enc1.ndim == 2 and enc1.shape[1] > 0 else INPUT_DIM
    latent = mean.shape[0] if isinstance(mean, torch.Tensor) and mean.ndim == 2 and mean.shape[0] > 0 else LATENT
    return int(input_dim), int(latent)


def load_vae(state_dict: Mapping[str, torch.Tensor]) -> VAE:
    """Build the paper's VAE from a state dict, checking every key, shape and value first.

    Its input and latent sizes are read from the state dict (the FE's 256 and 50, or those of a VAE
    trained on another network's activations). A state dict without the scaler buffers (a VAE saved
    before they existed) loads as unscaled (identity standardisation), which is how it was trained.

    Raises:
        TypeError: ``state_dict`` is not a mapping of names to tensors.
        ValueError: it is not a VAE's (a missing or unexpected key, a shape that does not fit), a tensor is
            not float32 values on the CPU, a value is NaN or inf, an ``input_std`` is not positive (the encoder
            divides by it), or the weights read an input of ones as NaN or inf (:func:`unit_input_problem`).
    """
    if not isinstance(state_dict, Mapping):
        raise TypeError(f"state_dict must be a VAE's state dict (a mapping of names to tensors), got "
                        f"{type(state_dict).__name__}")
    bad = [k for k, v in state_dict.items() if not isinstance(v, torch.Tensor)]
    if bad:
        raise TypeError(f"state_dict[{bad[0]!r}] is a {type(state_dict[bad[0]]).__name__}, expected a torch.Tensor "
                        "(torch.from_numpy converts an array)")
    state_dict = dict(state_dict)
    kind = next(((k, v) for k, v in state_dict.items() if v.dtype != torch.float32 or v.device.type != "cpu"), None)
    if kind is not None:  # float16, bool or complex weights read as NaN or not at all; a meta tensor holds no values
        k, v = kind
        what = (f"a {str(v.dtype).removeprefix('torch.')} tensor" if v.device.type == "cpu" else
                f"a tensor on device {v.device.type}, which holds no values here")
        raise ValueError(f"VAE state dict: {k} is {what}; expected float32 values (what train-vae saves)")
    vae = VAE(*_state_dict_sizes(state_dict))
    expected = vae.state_dict()
    if not any(k in state_dict for k in SCALER_KEYS):
        state_dict = {**state_dict, **{k: expected[k] for k in SCALER_KEYS}}
    problem = state_dict_problem(vae, state_dict, finite=False)
    if problem is not None:
        raise ValueError(f"not a VAE state dict: {problem}")
    nonfinite = [k for k, v in state_dict.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if nonfinite:
        raise ValueError(f"VAE state dict: {nonfinite[0]} holds NaN or inf")
    std = state_dict["input_std"]
    if not bool((std > 0).all()):
        raise ValueError(f"VAE state dict: input_std must be positive in every dimension (the encoder divides by "
                         f"it), got {float(std.min()):g} at dimension {int(std.argmin())}")
    vae.load_state_dict(state_dict)
    vae.eval()
    problem = unit_input_problem(vae)
    if problem is not None:
        raise ValueError(f"VAE state dict: {problem}")
    return vae


def unit_input_problem(vae: VAE) -> str | None:
    """Do the weights read an input of ones (every activation 1) as finite numbers: its latent mean and
    log-variance, their KL to the prior and the reconstruction error of the mean? One line naming what is not
    finite, or None. Finite weights can still overflow (a huge weight or input mean, a tiny ``input_std``):
    every reading would then be NaN or inf."""
    with torch.no_grad():
        x = torch.ones(1, vae.input_dim)
        mu, logvar = vae.encode(x)
        readings = {"latent mean": mu, "log-variance": logvar,
                    "KL": (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(dim=-1),
                    "reconstruction error": (vae.decode(mu) - vae.scale(x)).pow(2).sum(dim=-1)}
    bad = [name for name, value in readings.items() if not bool(torch.isfinite(value).all())]
    if not bad:
        return None
    return (f"its weights read an input of ones as NaN or inf (its {', '.join(bad)}): a weight, input_mean or "
            "input_std out of range overflows float32")

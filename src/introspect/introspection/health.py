"""Is a trained VAE's latent informative? Its active units, KL per dimension and reconstruction on a
dataset (:class:`~.records.VaeHealth`), measured without sampling; and the two faults read from that
record: a collapsed posterior (too few active units) and a reconstruction worse than the data's mean
(R² below 0)."""

from __future__ import annotations

import math

import numpy as np
import torch

from introspect.introspection.records import VaeHealth
from introspect.introspection.vae import VAE

ACTIVE_UNIT_THRESHOLD = 0.01  # Burda et al. 2016: a latent dim is active if Var_x E[z|x] exceeds this
COLLAPSED_BELOW = 5  # fewer active units than this: the latent carries (almost) nothing
MIN_RECON_R2 = 0.0  # a reconstruction R² below this does worse than predicting each dimension's mean


def reconstructs_worse_than_mean(health: VaeHealth) -> bool:
    """Does the VAE reconstruct its data (decoded from the mean) worse than predicting each dimension's data
    mean, R² < :data:`MIN_RECON_R2`? Its decoder then says nothing about the data, and its reconstruction
    error measures the decoder's fault. False when the record holds no R²."""
    r2 = health.recon_r2
    return isinstance(r2, (int, float)) and not isinstance(r2, bool) and math.isfinite(r2) and r2 < MIN_RECON_R2


def vae_health(vae: VAE, activations: np.ndarray, batch_size: int = 4096) -> VaeHealth:
    """Is the latent informative? Measured on ``activations`` (raw, N × ``vae.input_dim``, at least two rows,
    finite; a ValueError or TypeError naming the argument otherwise), without sampling.

    - ``active_units``: latent dims whose variance over the data of E[z|x] (the mean) exceeds
      :data:`ACTIVE_UNIT_THRESHOLD` (Burda et al. 2016);
    - ``kl_per_dim``: mean KL(q(z_d|x) ‖ N(0, 1)) over the data, per latent dim;
    - ``recon_r2``: 1 − SSE / SST of the reconstruction decoded from the mean, in the
      standardised space the VAE models, against predicting each dim's data mean (0: no better).
    """
    if not isinstance(vae, VAE):
        raise TypeError(f"vae must be an introspect VAE (load_vae(state)), got {type(vae).__name__}")
    if not isinstance(batch_size, int) or isinstance(batch_size, bool) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
    try:
        x_np = np.asarray(activations, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"activations must be a numeric N x {vae.input_dim} array, got "
                        f"{type(activations).__name__} ({exc})") from None
    if x_np.ndim != 2 or x_np.shape[1] != vae.input_dim:
        raise ValueError(f"activations must be N x {vae.input_dim} (the VAE's input_dim), got shape {x_np.shape}")
    if len(x_np) < 2:
        raise ValueError(f"activations has {len(x_np)} row(s): the health of a VAE (a variance over the data) is "
                         "measured on at least two")
    if not np.isfinite(x_np).all():
        raise ValueError("activations hold NaN or inf")
    x = torch.as_tensor(x_np)
    mus, kls, sse = [], [], 0.0
    with torch.no_grad():
        xs_all = vae.scale(x)
        for i in range(0, len(x), batch_size):
            xs = xs_all[i : i + batch_size]
            mu, logvar = vae.encode_scaled(xs)
            mus.append(mu)
            kls.append((-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(dim=0))
            sse += float((vae.decode(mu) - xs).double().pow(2).sum())
        mu = torch.cat(mus).double()
        sst = float((xs_all.double() - xs_all.double().mean(dim=0)).pow(2).sum())
    var_mu = mu.var(dim=0, unbiased=False)
    kl = (torch.stack(kls).sum(dim=0).double() / len(x))
    active = int((var_mu > ACTIVE_UNIT_THRESHOLD).sum())
    return VaeHealth(
        rows=int(len(x)),
        latent=int(mu.shape[1]),
        active_units=active,
        threshold=ACTIVE_UNIT_THRESHOLD,
        collapsed=active < COLLAPSED_BELOW,
        collapsed_below=COLLAPSED_BELOW,
        kl_per_dim=[round(float(v), 6) for v in kl],
        kl_total=round(float(kl.sum()), 6),
        var_mu_per_dim=[round(float(v), 6) for v in var_mu],
        mean_abs_mu=round(float(mu.abs().mean()), 6),
        recon_r2=round(1.0 - sse / sst, 6) if sst > 0 else float("nan"),
        standardized=bool((vae.input_std != 1).any() or (vae.input_mean != 0).any()),
    )

"""The VAE's reading of recorded activations, row by row: the one function the monitor and any other
network's recording use."""

from __future__ import annotations

import numpy as np
import torch

from introspect.introspection.vae import VAE
from introspect.monitor.records import InternalStateTrace


def internal_state_trace(vae: VAE, activations: np.ndarray, batch_size: int = 4096) -> InternalStateTrace:
    """The internal state of each row of ``activations`` (N × ``vae.input_dim``, raw, as recorded from any
    network the VAE was trained on): latent means and log-variances, the reconstruction error decoded from
    the mean (no sampling: the same rows give the same numbers) in the standardised space the VAE models,
    summed over its input dimensions, and KL(q(z|x) ‖ N(0, I)) summed over the latent dimensions.

    Raises:
        TypeError, ValueError: what :meth:`VAE.encode` refuses (not N × input_dim, NaN or inf).
    """
    x = torch.as_tensor(np.asarray(activations, dtype=np.float32))
    if x.ndim != 2:
        raise ValueError(f"activations must be N x {vae.input_dim}, got shape {tuple(x.shape)}")
    means, logvars, errors, kls = [], [], [], []
    with torch.no_grad():
        for i in range(0, len(x), batch_size):
            xb = x[i : i + batch_size]
            mu, logvar = vae.encode(xb)  # checks the width and finiteness
            errors.append((vae.decode(mu) - vae.scale(xb)).pow(2).sum(dim=-1))
            kls.append((-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(dim=-1))
            means.append(mu)
            logvars.append(logvar)
    if not means:  # no rows: empty arrays of the right widths
        empty = torch.zeros(0, vae.latent)
        means, logvars, errors, kls = [empty], [empty], [torch.zeros(0)], [torch.zeros(0)]
    return InternalStateTrace(
        latent_mean=torch.cat(means).numpy().astype(np.float32),
        latent_logvar=torch.cat(logvars).numpy().astype(np.float32),
        recon_error=torch.cat(errors).numpy().astype(np.float32),
        kl=torch.cat(kls).numpy().astype(np.float32),
    )

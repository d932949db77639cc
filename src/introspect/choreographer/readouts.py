"""What the actor-critic sees: a *readout* of the frozen feature network (SPEC §6 table).

``bbrl`` reads the FE's fc2 output; ``bbrl_scaled`` (our control) the same, standardised
with the fc2 half of the VAE file's input statistics. The four internal-state variants pass the
FE's activations (fc1 ⊕ fc2, post-ELU: the point the VAE was trained on)
through the VAE encoder, which starts from the trained VAE and is fine-tuned by
the actor-critic's loss.
"""

from __future__ import annotations

import torch
from torch import nn

from introspect.behaviours.networks import FEATURES, activation_vector
from introspect.choreographer import INTERNAL_STATE_VARIANTS, PAPER_NAMES, VAE_VARIANTS, VARIANTS  # noqa: F401

FC2_START = FEATURES  # fc2 is the second half of the activation vector fc1 ⊕ fc2 (the VAE's input)


class Readout(nn.Module):
    """Maps the FE's post-ELU activations (fc1, fc2) to the actor-critic's input."""

    d_in: int

    def forward(self, fc1: torch.Tensor, fc2: torch.Tensor, gen: torch.Generator | None = None) -> torch.Tensor:
        raise NotImplementedError


class FeatureReadout(Readout):
    """``bbrl``: the FE's fc2 output (128)."""

    d_in = FEATURES

    def forward(self, fc1, fc2, gen=None):
        return fc2


class ScaledFeatureReadout(Readout):
    """``bbrl_scaled``: fc2 standardised with the statistics the VAE's encoder uses (frozen buffers).

    It separates "well-scaled inputs help" from "the internal state helps"."""

    d_in = FEATURES

    def __init__(self, encoder: nn.Module):
        super().__init__()
        self.register_buffer("mean", encoder.input_mean[FC2_START:].detach().clone())
        self.register_buffer("std", encoder.input_std[FC2_START:].detach().clone())

    def forward(self, fc1, fc2, gen=None):
        return (fc2 - self.mean) / self.std


class InternalStateReadout(Readout):
    """The VAE encoder on fc1 ⊕ fc2, combined per variant. Its parameters are trainable."""

    def __init__(self, variant: str, encoder: nn.Module):
        super().__init__()
        if variant not in INTERNAL_STATE_VARIANTS:
            raise ValueError(f"not an internal-state variant: {variant}")
        self.variant = variant
        self.encoder = encoder  # a module with encode(x) -> (mu, logvar)
        latent = encoder.latent
        self.d_in = {"means_fe": FEATURES + latent, "means": latent, "means_logvar": 2 * latent, "sample": latent}[variant]

    def forward(self, fc1, fc2, gen=None):
        mu, logvar = self.encoder.encode(activation_vector(fc1, fc2))
        if self.variant == "means_fe":
            return torch.cat([fc2, mu], dim=-1)
        if self.variant == "means":
            return mu
        if self.variant == "means_logvar":
            return torch.cat([mu, logvar], dim=-1)
        eps = torch.randn(mu.shape, generator=gen)
        return mu + torch.exp(0.5 * logvar) * eps


def make_readout(variant: str, encoder: nn.Module | None = None) -> Readout:
    """The readout of ``variant``; every variant but ``bbrl`` needs the trained VAE (``encoder``)."""
    if variant == "bbrl":
        return FeatureReadout()
    if variant not in VAE_VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    if encoder is None:
        raise ValueError(f"variant {variant} needs a trained VAE encoder")
    if variant == "bbrl_scaled":
        return ScaledFeatureReadout(encoder)
    return InternalStateReadout(variant, encoder)

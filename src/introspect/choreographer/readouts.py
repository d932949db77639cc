"""What the actor-critic sees: a *readout* of the frozen feature network (protocol §6 table).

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
from introspect.choreographer import INTERNAL_STATE_VARIANTS, VAE_VARIANTS, VARIANTS
from introspect.introspection.vae import VAE

FC2_START = FEATURES  # fc2 is the second half of the activation vector fc1 ⊕ fc2 (the VAE's input)


class Readout(nn.Module):
    """Maps the FE's post-ELU activations (fc1, fc2) to the actor-critic's input."""

    d_in: int

    def forward(self, fc1: torch.Tensor, fc2: torch.Tensor,
                gen: torch.Generator | list[torch.Generator] | None = None) -> torch.Tensor:
        """``fc1``, ``fc2``: one row or a batch ``[B, 128]``; ``gen``: what a sampling readout draws from
        (a list: one generator per row of a batch)."""
        raise NotImplementedError


class FeatureReadout(Readout):
    """``bbrl``: the FE's fc2 output (128)."""

    d_in = FEATURES

    def forward(self, fc1: torch.Tensor, fc2: torch.Tensor,
                gen: torch.Generator | list[torch.Generator] | None = None) -> torch.Tensor:
        return fc2


class DiagnosticFeatureReadout(Readout):
    """``bbrl`` with a diagnostic change of its input: ``gain * (fc2 - mean)``, ``mean`` the VAE file's fc2
    mean or 0 (frozen buffers). Not a variant of the paper: it measures how BBRL's speed depends on the
    scale and offset of what it reads."""

    d_in = FEATURES

    gain: torch.Tensor  # buffers (register_buffer), frozen
    mean: torch.Tensor

    def __init__(self, gain: float, mean: torch.Tensor | None):
        super().__init__()
        self.register_buffer("gain", torch.tensor(float(gain)))
        self.register_buffer("mean", torch.zeros(FEATURES) if mean is None else mean.detach().clone())

    def forward(self, fc1: torch.Tensor, fc2: torch.Tensor,
                gen: torch.Generator | list[torch.Generator] | None = None) -> torch.Tensor:
        return (fc2 - self.mean) * self.gain


class ScaledFeatureReadout(Readout):
    """``bbrl_scaled``: fc2 standardised with the statistics the VAE's encoder uses (frozen buffers).

    It separates "well-scaled inputs help" from "the internal state helps"."""

    d_in = FEATURES

    mean: torch.Tensor  # buffers (register_buffer), frozen
    std: torch.Tensor

    def __init__(self, encoder: VAE):
        super().__init__()
        self.register_buffer("mean", encoder.input_mean[FC2_START:].detach().clone())
        self.register_buffer("std", encoder.input_std[FC2_START:].detach().clone())

    def forward(self, fc1: torch.Tensor, fc2: torch.Tensor,
                gen: torch.Generator | list[torch.Generator] | None = None) -> torch.Tensor:
        return (fc2 - self.mean) / self.std


class InternalStateReadout(Readout):
    """The VAE encoder on fc1 ⊕ fc2, combined per variant. Its parameters are trainable."""

    def __init__(self, variant: str, encoder: VAE):
        super().__init__()
        if variant not in INTERNAL_STATE_VARIANTS:
            raise ValueError(f"not an internal-state variant: {variant}")
        self.variant = variant
        self.encoder = encoder  # a VAE: scale(x), then encode_scaled(xs) -> (mu, logvar)
        latent = encoder.latent
        widths = {"means_fe": FEATURES + latent, "means": latent, "means_logvar": 2 * latent, "sample": latent}
        self.d_in = widths[variant]

    def forward(self, fc1: torch.Tensor, fc2: torch.Tensor,
                gen: torch.Generator | list[torch.Generator] | None = None) -> torch.Tensor:
        # encode() without its argument checks: the FE's activations fit by construction, and a NaN in them
        # is the training's to report (a non-finite loss), not a bad argument
        encoder = self.encoder
        mu, logvar = encoder.encode_scaled(encoder.scale(activation_vector(fc1, fc2)))
        if self.variant == "means_fe":
            return torch.cat([fc2, mu], dim=-1)
        if self.variant == "means":
            return mu
        if self.variant == "means_logvar":
            return torch.cat([mu, logvar], dim=-1)
        if isinstance(gen, list):  # a batch of episodes, one generator per row (each draws as one row alone)
            eps = torch.stack([torch.randn(mu.shape[-1], generator=g) for g in gen])
        else:
            eps = torch.randn(mu.shape, generator=gen)
        return mu + torch.exp(0.5 * logvar) * eps


def make_readout(variant: str, encoder: VAE | None = None, fc2_gain: float = 1.0,
                 fc2_centre: bool = False) -> Readout:
    """The readout of ``variant``; every variant but ``bbrl`` needs the trained VAE (``encoder``).
    ``fc2_gain`` / ``fc2_centre`` (bbrl only, the latter with ``encoder``): :class:`DiagnosticFeatureReadout`."""
    if variant == "bbrl":
        if fc2_gain == 1.0 and not fc2_centre:
            return FeatureReadout()
        if fc2_centre and encoder is None:
            raise ValueError("fc2_centre needs the VAE file's statistics (its encoder)")
        centre = encoder.input_mean[FC2_START:] if fc2_centre and encoder is not None else None
        return DiagnosticFeatureReadout(fc2_gain, centre)
    if variant not in VAE_VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    if encoder is None:
        raise ValueError(f"variant {variant} needs a trained VAE encoder")
    if variant == "bbrl_scaled":
        return ScaledFeatureReadout(encoder)
    return InternalStateReadout(variant, encoder)

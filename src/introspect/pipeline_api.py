"""Library entry points shared by the CLI and the sweep workers: load inputs, validate, run one job."""

from __future__ import annotations

from pathlib import Path

from introspect.errors import UsageError


def load_encoder(vae_path: str | Path):
    """The trained VAE from a weights-only state dict (its encoder is what the readouts use)."""
    from introspect.fileio import safe_torch_load
    from introspect.introspection.vae import load_vae

    from introspect.behaviours.io import check_state_dict
    from introspect.fileio import read_json_dict
    from introspect.introspection.vae import SCALER_KEYS, VAE

    state = safe_torch_load(vae_path, "VAE")
    if isinstance(state, dict) and not any(k in state for k in SCALER_KEYS):  # saved before the scaler existed
        state = {**state, **{k: v for k, v in VAE().state_dict().items() if k in SCALER_KEYS}}
    check_state_dict(VAE(), state, f"VAE {vae_path}")  # names the bad key; refuses NaN/inf
    sidecar = Path(vae_path).with_suffix(".json")
    if sidecar.exists():
        point = read_json_dict(sidecar, "VAE info").get("point", "post")
        if point != "post":
            raise UsageError(f"VAE {vae_path} was trained on {point}-activation recordings; the readouts feed "
                             "post-ELU activations, so it would read a different signal than it learned")
    try:
        return load_vae(state)
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise UsageError(f"VAE {vae_path}: {exc}") from None


def run_choreographer(
    out: str | Path,
    variant: str,
    behaviours: str | Path | None = None,
    vae: str | Path | None = None,
    progress: bool = False,
    **fields,
) -> dict:
    """Validate everything first (nothing is written on bad input), then train one run."""
    from introspect.behaviours.io import load_behaviours
    from introspect.choreographer import VAE_VARIANTS
    from introspect.choreographer.train import ChoreographerConfig, train_choreographer

    config = ChoreographerConfig(variant=variant, **fields)
    config.validate()
    if variant in VAE_VARIANTS and vae is None:
        raise UsageError(f"variant {variant} needs a trained VAE: pass --vae FILE")
    if variant == "bbrl" and vae is not None:
        raise UsageError("variant bbrl reads the feature network only: drop --vae")
    net = load_behaviours(behaviours)
    encoder = load_encoder(vae) if vae is not None else None
    provenance = {"behaviours": str(behaviours) if behaviours else "shipped", "vae": str(vae) if vae else None}
    return train_choreographer(config, out, net, encoder, progress=progress, provenance=provenance)

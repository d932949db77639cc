"""The VAE file and the files beside it: one place for their names and for loading a VAE safely."""

from __future__ import annotations

from pathlib import Path

from introspect.errors import UsageError
from introspect.fileio import check_state_dict, read_json_dict, safe_torch_load
from introspect.introspection.recorder import ENCODER_POINT
from introspect.introspection.records import VaeInfo
from introspect.introspection.vae import SCALER_KEYS, VAE, load_vae
from introspect.rundir import FAILED_FILE


def vae_outputs(out: str | Path) -> dict[str, Path]:
    """The fixed set of files ``train-vae --out OUT`` writes, by role."""
    out = Path(out)
    if out.name in ("", ".", ".."):
        raise UsageError(f"--out {out} names no file")
    return {"VAE": out, "loss log": out.with_suffix(".csv"), "info file": vae_info_path(out),
            "checkpoint": out.with_suffix(".ckpt"), "failure note": out.with_suffix("." + FAILED_FILE)}


def vae_info_path(vae_path: str | Path) -> Path:
    """The VAE's info file (written by train-vae): what it was trained on, its split, its health."""
    return Path(vae_path).with_suffix(".json")


def vae_info(vae_path: str | Path) -> VaeInfo | None:
    """The VAE's info file, or None if it has none (UsageError if it is not the record train-vae writes)."""
    side = vae_info_path(vae_path)
    if not side.exists():
        return None
    try:
        return VaeInfo.from_json(read_json_dict(side, "VAE info"))
    except ValueError as exc:  # a value of the wrong kind: its health not an object...
        raise UsageError(f"VAE info {side} is not the record train-vae writes ({exc})") from None


def load_vae_file(vae_path: str | Path) -> VAE:
    """The trained VAE from a weights-only state dict (its encoder is what the readouts use).

    UsageError naming the problem: not a state dict of this architecture, NaN/inf, or a VAE trained
    on pre-ELU recordings (the readouts feed post-ELU activations)."""
    state = safe_torch_load(vae_path, "VAE")
    if isinstance(state, dict) and not any(k in state for k in SCALER_KEYS):  # saved before the scaler existed
        state = {**state, **{k: v for k, v in VAE().state_dict().items() if k in SCALER_KEYS}}
    check_state_dict(VAE(), state, f"VAE {vae_path}")
    info = vae_info(vae_path)
    point = info.recorded_point() if info is not None else ENCODER_POINT
    if point != ENCODER_POINT:
        raise UsageError(f"VAE {vae_path} was trained on {point}-activation recordings; the readouts feed "
                         f"{ENCODER_POINT}-ELU activations, so it would read a different signal than it learned")
    try:
        return load_vae(state)
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise UsageError(f"VAE {vae_path}: {exc}") from None

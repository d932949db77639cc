"""Save/load of the reactive behaviours, and the weights shipped inside the package."""

from __future__ import annotations

from pathlib import Path

import torch

from introspect.behaviours.networks import ReactiveNet
from introspect.errors import UsageError
from introspect.fileio import atomic_torch_save, atomic_write_json, safe_torch_load

BEHAVIOURS_FILE = "behaviours.pt"
# The shipped behaviours, cloned noise-free. Every noise level uses them: the reference's cloning has no
# noise; experiment 3 puts noise on the inputs of the choreographer's training (SPEC §7).
SHIPPED_DIR = Path(__file__).parent / "weights" / "noise_0.00"


def save_behaviours(net: ReactiveNet, out_dir: str | Path, meta: dict | None = None) -> Path:
    out = Path(out_dir)
    path = out / BEHAVIOURS_FILE
    atomic_torch_save(path, net.state_dict())
    if meta is not None:
        atomic_write_json(out / "behaviours.json", meta)
    return path


def load_behaviours(path: str | Path | None = None) -> ReactiveNet:
    """Load a plain state dict (``weights_only=True``) from a folder or a ``.pt`` file.

    ``None`` means the shipped (noise-free) behaviours, whatever the noise level. Shape
    mismatches and anything that is not a weights-only state dict raise :class:`UsageError`.
    """
    p = SHIPPED_DIR if path is None else Path(path)
    if p.is_dir():
        p = p / BEHAVIOURS_FILE
    if not p.exists():
        raise UsageError(f"behaviours not found: {p}")
    state = safe_torch_load(p, "behaviours")
    net = ReactiveNet()
    check_state_dict(net, state, f"behaviours {p}")
    net.load_state_dict(state)
    net.eval()
    return net


def check_state_dict(model: torch.nn.Module, state: object, what: str) -> None:
    """Raise UsageError naming the first missing/unexpected key or wrong shape."""
    if not isinstance(state, dict):
        raise UsageError(f"{what} is not a state dict")
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    extra = [k for k in state if k not in expected]
    if missing or extra:
        raise UsageError(f"{what} does not match the architecture (missing {missing[:3]}, unexpected {extra[:3]})")
    for k, v in expected.items():
        got = state[k]
        if not isinstance(got, torch.Tensor) or got.shape != v.shape:
            shape = tuple(got.shape) if isinstance(got, torch.Tensor) else type(got).__name__
            raise UsageError(f"{what}: {k} has shape {shape}, expected {tuple(v.shape)}")
        if not torch.isfinite(got).all():
            raise UsageError(f"{what}: {k} holds NaN or inf")

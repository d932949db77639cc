"""Save/load of the reactive behaviours, and the weights shipped inside the package."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from introspect.behaviours.networks import ReactiveNet
from introspect.env.options import BLOCK_YAWS, GOALS
from introspect.errors import UsageError
from introspect.fileio import atomic_torch_save, atomic_write_json
from introspect.loading import check_state_dict, safe_torch_load

BEHAVIOURS_FILE = "behaviours.pt"
# The shipped behaviours, cloned noise-free. Every noise level uses them: the reference's cloning has no
# noise; experiment 3 puts noise on the inputs of the choreographer's training (protocol §7).
SHIPPED_DIR = Path(__file__).parent / "weights" / "noise_0.00"


def save_behaviours(net: ReactiveNet, out_dir: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """``behaviours.pt`` (a plain state dict), after its ``behaviours.json`` (``meta``): the state dict
    is written last, so a folder holding it holds everything."""
    out = Path(out_dir)
    path = out / BEHAVIOURS_FILE
    if meta is not None:
        atomic_write_json(out / "behaviours.json", meta)
    atomic_torch_save(path, net.state_dict())
    return path


def behaviours_file(path: str | Path | None) -> Path:
    """The state-dict file a ``--behaviours`` argument names: a ``.pt`` file, or a folder's
    ``behaviours.pt``; None means the shipped one."""
    p = SHIPPED_DIR if path is None else Path(path)
    return p / BEHAVIOURS_FILE if p.is_dir() else p


def load_behaviours(path: str | Path | None = None) -> ReactiveNet:
    """Load a plain state dict (``weights_only=True``) from a folder or a ``.pt`` file.

    ``None`` means the shipped (noise-free) behaviours, whatever the noise level. Shape
    mismatches and anything that is not a weights-only state dict raise :class:`UsageError`.
    """
    p = behaviours_file(path)
    if not p.exists():
        raise UsageError(f"behaviours not found: {p}")
    state = safe_torch_load(p, "behaviours")
    if isinstance(state, dict):  # cloned before these were stored: the true input, Gymnasium's env
        state.setdefault("approach_input_offset", torch.tensor(0.0))
        state.setdefault("env_goal", torch.tensor(0))
        state.setdefault("env_block_yaw", torch.tensor(0))
    net = ReactiveNet()
    check_state_dict(net, state, f"behaviours {p}")
    for key, names in (("env_goal", GOALS), ("env_block_yaw", BLOCK_YAWS)):
        if state[key].dtype != torch.int64 or not 0 <= int(state[key]) < len(names):
            raise UsageError(f"behaviours {p}: {key} must be an int64 index into {', '.join(names)}, "
                             f"got {state[key].tolist()!r}")
    net.load_state_dict(state)
    net.eval()
    return net

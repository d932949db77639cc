"""Record neuron activations of named modules of any ``torch.nn.Module`` with forward hooks.

``point="post"`` reads a layer after the activation function that follows it, ``point="pre"``
reads the layer's own output. The reference recorded pre-activation values but trained on
post-activation ones; here one recorder records at one chosen point, and the VAE is fed the
same point it was recorded at.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn
from torch.utils.hooks import RemovableHandle

from introspect.introspection.config import POINTS, Point

# Modules that count as "the activation that follows a layer" when looking one up in the
# parent. Softmax and friends are left out: they are output heads, not hidden nonlinearities.
ACTIVATION_TYPES: tuple[type[nn.Module], ...] = (
    nn.ELU,
    nn.ReLU,
    nn.ReLU6,
    nn.LeakyReLU,
    nn.PReLU,
    nn.RReLU,
    nn.SELU,
    nn.CELU,
    nn.GELU,
    nn.SiLU,
    nn.Mish,
    nn.Tanh,
    nn.Sigmoid,
    nn.Hardtanh,
    nn.Hardswish,
    nn.Hardsigmoid,
    nn.Softplus,
    nn.Softsign,
    nn.Tanhshrink,
    nn.LogSigmoid,
    nn.Threshold,
    nn.GLU,
)


def _following_activation(model: nn.Module, name: str) -> nn.Module | None:
    """The activation module placed directly after ``name`` in its parent, if there is one.

    Order of registration is the only structural hint a generic module gives; for
    ``nn.Sequential`` it is also the order of execution.
    """
    parent_name, _, child_name = name.rpartition(".")
    parent = model.get_submodule(parent_name) if parent_name else model
    # ``_modules`` (not ``named_children``) so a shared activation instance registered under
    # two names is still seen at both positions.
    keys = list(parent._modules.keys())
    i = keys.index(child_name)
    if i + 1 < len(keys):
        nxt = parent._modules[keys[i + 1]]
        if isinstance(nxt, ACTIVATION_TYPES):
            return nxt
    return None


class ActivationRecorder:
    """Forward hooks on named modules, active only inside a ``with`` block.

    Examples:
        >>> with ActivationRecorder(model, ["fc1", "fc2"], point="post") as rec:
        ...     model(x)
        >>> acts = rec.activations()  # (..., d_fc1 + d_fc2), in the order of ``names``

    ``point="post"`` finds the activation module directly following each named module in
    its parent and records that module's output; for networks that apply the activation
    functionally inside ``forward`` (``F.elu(self.fc1(x))``) pass ``activation=F.elu`` and it
    is applied to the module's output inside the hook (it then takes precedence over any
    following activation module). ``point="pre"`` records the module's own output.

    Recorded tensors are detached copies (so in-place activations downstream cannot change
    them). By default only the latest forward call is kept; with ``accumulate=True`` every
    call is kept and :meth:`get` / :meth:`activations` concatenate calls along dim 0.
    """

    def __init__(
        self,
        model: nn.Module,
        names: Sequence[str],
        point: Point = "post",
        activation: Callable[[torch.Tensor], torch.Tensor] | None = None,
        accumulate: bool = False,
    ) -> None:
        if isinstance(names, str):
            names = [names]
        if not isinstance(names, Sequence) or not all(isinstance(n, str) for n in names):
            raise TypeError(f"names must be module names (str), got {list(names)!r}")
        if not names:
            raise ValueError("ActivationRecorder needs at least one module name")
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate module names: {list(names)}")
        if point not in POINTS:
            raise ValueError(f"point must be 'pre' or 'post', got {point!r}")
        modules = dict(model.named_modules())
        unknown = [n for n in names if n not in modules or n == ""]
        if unknown:
            known = [n for n in modules if n]
            raise ValueError(f"unknown module name(s) {unknown}; the model has: {known}")

        self.model = model
        self.names: list[str] = list(names)
        self.point: Point = point
        self.activation = activation
        self.accumulate = accumulate
        self._modules = {n: modules[n] for n in self.names}
        # Resolved up front so a missing activation is reported before any forward pass.
        self._act_modules: dict[str, nn.Module] = {}
        if point == "post" and activation is None:
            missing = []
            for n in self.names:
                act = _following_activation(model, n)
                if act is None:
                    missing.append(n)
                else:
                    self._act_modules[n] = act
            if missing:
                raise ValueError(
                    f"point='post' but no activation module directly follows {missing} in its "
                    "parent; pass activation=<function> (e.g. torch.nn.functional.elu) if the "
                    "parent applies it functionally, or use point='pre'"
                )
        self._handles: list[RemovableHandle] = []
        self._records: dict[str, list[torch.Tensor]] = {n: [] for n in self.names}
        # Output of a named module waiting for its following activation module to run.
        self._pending: dict[str, torch.Tensor | None] = {n: None for n in self.names}

    # -- hooks ---------------------------------------------------------------------------

    def _store(self, name: str, value: torch.Tensor) -> None:
        value = value.detach().clone()
        if self.accumulate:
            self._records[name].append(value)
        else:
            self._records[name] = [value]

    def _module_hook(self, name: str) -> Callable[..., None]:
        def hook(module: nn.Module, inputs: tuple[object, ...], output: object) -> None:
            if not isinstance(output, torch.Tensor):
                raise TypeError(f"module {name!r} returned {type(output).__name__}, not a Tensor")
            if self.point == "pre":
                self._store(name, output)
            elif self.activation is not None:
                with torch.no_grad():
                    self._store(name, self.activation(output))
            else:
                # Remember the exact tensor: the following activation hook records only a
                # call whose input *is* this output, so a shared activation instance (or one
                # called elsewhere) is not mistaken for this layer's.
                self._pending[name] = output

        return hook

    def _activation_hook(self, name: str) -> Callable[..., None]:
        def hook(module: nn.Module, inputs: tuple[object, ...], output: object) -> None:
            pending = self._pending[name]
            if pending is not None and inputs and inputs[0] is pending:
                self._pending[name] = None
                assert isinstance(output, torch.Tensor)
                self._store(name, output)

        return hook

    # -- lifecycle -----------------------------------------------------------------------

    def attach(self) -> ActivationRecorder:
        """Register the hooks (``with`` does this); recorded values are kept."""
        if self._handles:
            return self
        for n in self.names:
            self._handles.append(self._modules[n].register_forward_hook(self._module_hook(n)))
            if n in self._act_modules:
                act = self._act_modules[n]
                self._handles.append(act.register_forward_hook(self._activation_hook(n)))
        return self

    def remove(self) -> None:
        """Remove every hook, so the model runs at no extra cost; recorded values stay."""
        for h in self._handles:
            h.remove()
        self._handles.clear()
        self._pending = {n: None for n in self.names}

    def __enter__(self) -> ActivationRecorder:
        return self.attach()

    def __exit__(self, *exc: object) -> None:
        self.remove()

    def clear(self) -> None:
        """Forget everything recorded so far."""
        self._records = {n: [] for n in self.names}

    # -- reading -------------------------------------------------------------------------

    def calls(self, name: str) -> list[torch.Tensor]:
        """Every recorded call of ``name`` (one element unless ``accumulate=True``)."""
        if name not in self._records:
            raise ValueError(f"{name!r} is not recorded; recorded names: {self.names}")
        return list(self._records[name])

    def get(self, name: str) -> torch.Tensor:
        """The recorded activations of one module (calls concatenated along dim 0)."""
        recs = self.calls(name)
        if not recs:
            raise RuntimeError(f"nothing recorded for {name!r}: run a forward pass in the block")
        return recs[0] if len(recs) == 1 else torch.cat(recs, dim=0)

    def activations(self) -> torch.Tensor:
        """All named modules' activations concatenated along the last dim, in ``names`` order.

        Outputs of the same shape but their last dim (linear layers) are concatenated as they are. Outputs of
        other shapes (a conv layer's ``N×C×H×W`` beside a linear layer's ``N×D``) are first flattened per row
        (dim 0), which they must share: the result is ``N × (C·H·W + D)``. A ValueError names the layers
        whose outputs share no rows."""
        outs = [self.get(n) for n in self.names]
        if all(o.ndim >= 1 and o.shape[:-1] == outs[0].shape[:-1] for o in outs):
            return torch.cat(outs, dim=-1)
        if any(o.ndim < 1 or o.shape[0] != outs[0].shape[0] for o in outs):
            shapes = {n: tuple(o.shape) for n, o in zip(self.names, outs)}
            raise ValueError(f"the recorded outputs of {self.names} share no first (row) dimension: {shapes}; "
                             "record them in separate recorders")
        return torch.cat([o.reshape(o.shape[0], -1) for o in outs], dim=-1)

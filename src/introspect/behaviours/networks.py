"""The reactive network of BBRL (protocol §4): a feature extractor and one head per behaviour.

Module names are the paper's words (``fc1``, ``fc2``, ``approach``, ``grasp``,
``retract``) because introspection hooks them by name.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from introspect.behaviours.config import APPROACH_INPUTS, FE_INITS
from introspect.env import BEHAVIOURS
from introspect.env.fetch_rot import NET_INPUT_DIM
from introspect.env.options import BLOCK_YAWS, GOALS, GYMNASIUM, EnvOptions

FEATURES = 128
# The activation vector introspection reads (protocol §6): the feature extractor's layers after their ELU,
# fc1 ⊕ fc2. ReactiveNet.feature_layers, FrozenPolicy.feature_layers and the recorder all use these.
FEATURE_LAYERS = ("fc1", "fc2")
FEATURE_ACTIVATION = F.elu
ACTIVATION_DIM = len(FEATURE_LAYERS) * FEATURES  # 256


def activation_vector(fc1: torch.Tensor, fc2: torch.Tensor) -> torch.Tensor:
    """fc1 ⊕ fc2 (post-ELU): what the recorder stores and the VAE encoder reads."""
    return torch.cat([fc1, fc2], dim=-1)
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
HEAD_DIMS = dict(zip(BEHAVIOURS, [("x", "y", "z"), ("x", "y", "z", "yaw"), ("x", "y", "z")]))  # only grasp turns


class BehaviourHead(nn.Module):
    """One behaviour: for each action dimension a mean and a log-std ``Linear(128, 1)``."""

    def __init__(self, dims: tuple[str, ...]):
        super().__init__()
        self.dims = dims
        self.mean = nn.ModuleDict({d: nn.Linear(FEATURES, 1) for d in dims})
        self.log_std = nn.ModuleDict({d: nn.Linear(FEATURES, 1) for d in dims})

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = torch.cat([self.mean[d](features) for d in self.dims], dim=-1)
        log_std = torch.cat([self.log_std[d](features) for d in self.dims], dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def fused(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Weights ``[2d, 128]`` and bias ``[2d]`` (means then log-stds) for one matmul at inference."""
        layers = [cast(nn.Linear, table[d]) for table in (self.mean, self.log_std) for d in self.dims]
        w = torch.cat([layer.weight for layer in layers], dim=0).detach().clone()
        b = torch.cat([layer.bias for layer in layers], dim=0).detach().clone()
        return w, b


class ReactiveNet(nn.Module):
    """FE ``fc1 = Linear(29, 128)`` -> ELU -> ``fc2 = Linear(128, 128)`` -> ELU, and three heads."""

    approach_input_offset: torch.Tensor  # buffers (register_buffer)
    env_goal: torch.Tensor
    env_block_yaw: torch.Tensor

    def __init__(self, fe_init: str = "xavier_normal", approach_input: str = "true",
                 env: EnvOptions = GYMNASIUM) -> None:
        super().__init__()
        if fe_init not in FE_INITS:
            raise ValueError(f"unknown FE init {fe_init!r}; choose from {', '.join(FE_INITS)}")
        # added to the relative-z input in the approach phase (EpisodeRunner): see APPROACH_INPUTS
        self.register_buffer("approach_input_offset", torch.tensor(APPROACH_INPUTS[approach_input]))
        # the environment the behaviours were cloned on, as indices into GOALS and BLOCK_YAWS: it travels
        # with the weights, and every later stage plays (or is refused) on it
        self.register_buffer("env_goal", torch.tensor(0))
        self.register_buffer("env_block_yaw", torch.tensor(0))
        self.set_env(env)
        self.fc1 = nn.Linear(NET_INPUT_DIM, FEATURES)
        self.fc2 = nn.Linear(FEATURES, FEATURES)
        if fe_init == "xavier_normal":
            nn.init.xavier_normal_(self.fc1.weight)
            nn.init.xavier_normal_(self.fc2.weight)
        self.approach = BehaviourHead(HEAD_DIMS["approach"])
        self.grasp = BehaviourHead(HEAD_DIMS["grasp"])
        self.retract = BehaviourHead(HEAD_DIMS["retract"])

    def feature_layers(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Post-ELU outputs of fc1 and fc2 (the activations introspection reads)."""
        h1 = FEATURE_ACTIVATION(self.fc1(x))
        return h1, FEATURE_ACTIVATION(self.fc2(h1))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        return self.feature_layers(x)[1]

    def head(self, behaviour: int) -> BehaviourHead:
        return (self.approach, self.grasp, self.retract)[behaviour]

    def act(self, behaviour: int, features: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """tanh(mean + std * eps): the reparameterised action of one head."""
        mean, log_std = self.head(behaviour)(features)
        return torch.tanh(mean + log_std.exp() * eps)

    def forward(self, x: torch.Tensor) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        feats = self.features(x)
        return {name: self.head(i)(feats) for i, name in enumerate(BEHAVIOURS)}

    def set_env(self, env: EnvOptions) -> None:
        """Record ``env`` as the environment these behaviours were cloned on."""
        self.env_goal.fill_(GOALS.index(env.goal))
        self.env_block_yaw.fill_(BLOCK_YAWS.index(env.block_yaw))

    def env_options(self) -> EnvOptions:
        """The environment these behaviours were cloned on."""
        return EnvOptions(GOALS[int(self.env_goal)], BLOCK_YAWS[int(self.env_block_yaw)])

    def feature_parameters(self) -> list[nn.Parameter]:
        return [*self.fc1.parameters(), *self.fc2.parameters()]


class FrozenPolicy:
    """Inference-only view of a :class:`ReactiveNet`: fused head matmuls, no autograd, no
    distribution objects. Same maths as ``ReactiveNet.act`` (equal up to float rounding);
    every inference path uses this one, so results are bit-reproducible.

    :meth:`action` is the per-step hot path: it writes into preallocated tensors with
    in-place kernels (``addmv`` is the kernel ``F.linear`` runs for a 1-D input), so a step
    costs a dozen small kernel calls and no allocation.
    """

    def __init__(self, net: ReactiveNet):
        with torch.no_grad():
            self.w1, self.b1 = net.fc1.weight.detach().clone(), net.fc1.bias.detach().clone()
            self.w2, self.b2 = net.fc2.weight.detach().clone(), net.fc2.bias.detach().clone()
            self.heads = [net.head(i).fused() for i in range(len(BEHAVIOURS))]
            self.dims = [len(net.head(i).dims) for i in range(len(BEHAVIOURS))]
            self.approach_input_offset = float(net.approach_input_offset)  # what the runner must feed it
            self.env = net.env_options()  # where the behaviours were cloned
        self._input_array: np.ndarray | None = None  # the array self._x views
        self._x = torch.empty(NET_INPUT_DIM)
        self._h1, self._h2 = torch.empty(FEATURES), torch.empty(FEATURES)
        self._eps = [torch.empty(d) for d in self.dims]
        self._head_out = [torch.empty(2 * d) for d in self.dims]  # means then log-stds
        self._mean = [out[:d] for out, d in zip(self._head_out, self.dims)]  # becomes the action in place
        self._log_std = [out[d:] for out, d in zip(self._head_out, self.dims)]
        self._action = [m.numpy() for m in self._mean]
        # The batched path: every head in one matrix (rows [start, start + 2d) are head b's), and per head
        # the columns of its means and log-stds padded to 4 (the padding repeats a column; masked out).
        starts = np.cumsum([0] + [2 * d for d in self.dims])[:-1]
        self._all_w = torch.cat([w for w, _ in self.heads])
        self._all_b = torch.cat([b for _, b in self.heads])
        def pad(cols: list[int]) -> list[int]:
            return cols + [cols[-1]] * (4 - len(cols))

        self._mean_cols = np.array([pad([s + j for j in range(d)]) for s, d in zip(starts, self.dims)])
        self._log_std_cols = np.array([pad([s + d + j for j in range(d)]) for s, d in zip(starts, self.dims)])
        self._rows = np.arange(1024)[:, None]  # row indices for a batch's gather (grown on demand)
        self._dim_mask = np.array([[1.0] * d + [0.0] * (4 - d) for d in self.dims], dtype=np.float32)

    # No torch.no_grad() here: the weights are detached copies, so no graph is built anyway,
    # and the decorator's context switch cost as much as the matmuls.
    def feature_layers(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Post-ELU fc1 and fc2 as new tensors (safe to keep, e.g. in an autograd graph)."""
        h1 = _elu(torch.addmv(self.b1, self.w1, x))
        return h1, _elu(torch.addmv(self.b2, self.w2, h1))

    def act(self, behaviour: int, features: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        w, b = self.heads[behaviour]
        d = self.dims[behaviour]
        out = torch.addmv(b, w, features)
        mean, log_std = out[..., :d], out[..., d:].clamp(LOG_STD_MIN, LOG_STD_MAX)
        return torch.tanh(mean + log_std.exp() * eps)

    def action(self, behaviour: int, net_input: np.ndarray, gen: torch.Generator) -> np.ndarray:
        """``act(behaviour, fc2(net_input), eps ~ N(0, 1) from gen)`` as a float32 array that is
        overwritten by the next call. The same kernels in the same order as :meth:`act`."""
        if net_input is not self._input_array:  # the runner reuses one input array: view it once
            self._input_array, self._x = net_input, torch.from_numpy(net_input)
        h1, h2 = self._h1, self._h2
        torch.addmv(self.b1, self.w1, self._x, out=h1)
        _elu_(h1)
        torch.addmv(self.b2, self.w2, h1, out=h2)
        _elu_(h2)
        w, b = self.heads[behaviour]
        eps = self._eps[behaviour].normal_(generator=gen)  # what torch.randn(d, generator=gen) draws
        torch.addmv(b, w, h2, out=self._head_out[behaviour])
        log_std = self._log_std[behaviour]
        log_std.clamp_(LOG_STD_MIN, LOG_STD_MAX).exp_().mul_(eps)
        self._mean[behaviour].add_(log_std).tanh_()
        return self._action[behaviour]


    def batch_feature_layers(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`feature_layers` of a batch ``[B, 29]`` (one matmul per layer; the rows may differ from
        one-row calls in the last bits)."""
        h1 = _elu(torch.addmm(self.b1, x, self.w1.t()))
        return h1, _elu(torch.addmm(self.b2, h1, self.w2.t()))

    def batch_actions(self, behaviours: np.ndarray, net_inputs: np.ndarray, eps: np.ndarray,
                      out: np.ndarray) -> np.ndarray:
        """Row ``k`` of ``out`` ``[B, 4]``: ``act(behaviours[k], fc2(net_inputs[k]), eps[k, :d])`` in its first
        ``d`` entries (the head's dimensions), 0 after them: one FE forward and one matmul of all heads."""
        if len(behaviours) > len(self._rows):
            self._rows = np.arange(len(behaviours))[:, None]
        _, h2 = self.batch_feature_layers(torch.from_numpy(net_inputs))
        heads = torch.addmm(self._all_b, h2, self._all_w.t()).numpy()
        rows = self._rows[: len(behaviours)]
        mean, std = heads[rows, self._mean_cols[behaviours]], heads[rows, self._log_std_cols[behaviours]]
        # the kernels of ``act`` on numpy arrays: tanh(mean + exp(clamp(log_std)) * eps)
        np.minimum(np.maximum(std, LOG_STD_MIN, out=std), LOG_STD_MAX, out=std)
        np.exp(std, out=std)
        std *= eps
        mean += std
        np.tanh(mean, out=out)
        out *= self._dim_mask[behaviours]
        return out


# FEATURE_ACTIVATION (F.elu) without its Python wrapper (the same kernel); F.elu if a torch release
# moves the private symbols.
_elu = getattr(getattr(torch._C, "_nn", None), "elu", None) or F.elu
_elu_ = getattr(getattr(torch._C, "_nn", None), "elu_", None) or F.elu_

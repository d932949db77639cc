"""The choreographer: an LSTM actor-critic that picks a behaviour at each decision point (protocol §5)."""

from __future__ import annotations

import torch
from torch import nn

from introspect.choreographer import INITS

HIDDEN = 32
N_BEHAVIOURS = 3



class ActorCritic(nn.Module):
    """``LSTMCell(d_in, 32)``, critic ``Linear(32, 1)``, actor ``Linear(32, 3)``.

    ``init="reference"`` (the authors' code): Xavier-normal on the critic's and actor's weights
    only; the LSTMCell and every bias keep PyTorch's defaults. ``"xavier_all"``: Xavier-normal
    on every weight, LSTM's included, and zero biases (this project's first version; with a
    near-zero input it leaves hidden states ~0.004 and logit gaps ~5e-4).
    """

    def __init__(self, d_in: int, init: str = "reference"):
        super().__init__()
        if init not in INITS:
            raise ValueError(f"unknown init {init!r}; choose from {', '.join(INITS)}")
        self.lstm = nn.LSTMCell(d_in, HIDDEN)
        self.critic = nn.Linear(HIDDEN, 1)
        self.actor = nn.Linear(HIDDEN, N_BEHAVIOURS)
        if init == "reference":
            for layer in (self.critic, self.actor):
                nn.init.xavier_normal_(layer.weight)
        else:
            for name, p in self.named_parameters():
                if "weight" in name:
                    nn.init.xavier_normal_(p)
                else:
                    nn.init.zeros_(p)

    def initial_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Reset each episode."""
        return torch.zeros(1, HIDDEN), torch.zeros(1, HIDDEN)

    def forward(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        h, c = self.lstm(x.reshape(1, -1), state)
        return self.critic(h).reshape(()), self.actor(h).reshape(-1), (h, c)

    def forward_batch(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """:meth:`forward` of ``B`` independent episodes: ``x`` ``[B, d_in]``, state ``([B, 32], [B, 32])``;
        values ``[B]``, logits ``[B, 3]``."""
        h, c = self.lstm(x, state)
        return self.critic(h).reshape(-1), self.actor(h), (h, c)


def a2c_losses(
    rewards: list[float],
    values: list[torch.Tensor],
    log_probs: list[torch.Tensor],
    gamma: float,
    tau: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Policy and value loss of one episode (reference A3C update).

    Returns ``R_i = r_i + gamma R_{i+1}`` with ``R`` after the last decision 0;
    value loss ``sum 0.5 (R_i - V_i)^2``; GAE ``g_i = delta_i + gamma tau g_{i+1}``
    with ``delta_i = r_i + gamma V_{i+1} - V_i`` (``V`` after the last is 0,
    values detached in delta); policy loss ``-sum log pi(a_i) g_i``.
    """
    R = torch.zeros(())
    gae = torch.zeros(())
    next_value = torch.zeros(())
    policy_loss = torch.zeros(())
    value_loss = torch.zeros(())
    for i in reversed(range(len(rewards))):
        R = gamma * R + rewards[i]
        value_loss = value_loss + 0.5 * (R - values[i]) ** 2
        delta = rewards[i] + gamma * next_value - values[i].detach()
        gae = gae * gamma * tau + delta
        policy_loss = policy_loss - log_probs[i] * gae
        next_value = values[i].detach()
    return policy_loss, value_loss

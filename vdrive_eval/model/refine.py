"""Dynamics-guided refinement head (the paper's "Dynamics-guided Refinement" equation).

Notation: B batch, T waypoints (6 at 2 Hz), d_c trajectory width, d_u action width.
``c`` [B, T, 2] is the VLA's trajectory (ego frame, metres), ``U = [u_{t-1}, u_t]`` [B, 2, 3] the
asynchronous actions of the diffusion policy (steer, throttle, brake). The head computes

    c_hat = Decode(TransformerEncoder(ReLU([Proj(c) + E_pos, Tile(MLP(U))]))) + c

with ``[., .]`` concatenation along features, ``E_pos`` [T, d_c] learnable and ``Tile`` repeating the
action embedding [B, d_u] over the T waypoints. The residual form means a zero ``Decode`` returns
``c`` unchanged. The ``lstm`` and ``gru`` variants replace the TransformerEncoder by a recurrent
encoder over the T waypoints (paper Table 4b); ``none`` returns ``c``.
"""

from __future__ import annotations

import torch
from torch import nn

REFINERS = ("transformer", "lstm", "gru", "none")


class RefinementHead(nn.Module):
    """``c_hat = Decode(Encoder(ReLU([Proj(c) + E_pos, Tile(MLP(U))]))) + c``.

    ``encoder``: ``transformer`` (the paper), ``lstm`` or ``gru`` (ablations).
    """

    def __init__(self, encoder: str = "transformer", horizon: int = 6, d_traj: int = 32,
                 d_action: int = 32, layers: int = 2, heads: int = 4, dropout: float = 0.0):
        super().__init__()
        if encoder not in REFINERS[:3]:
            raise ValueError(f"refinement encoder {encoder!r}: expected one of {REFINERS[:3]}")
        self.kind = encoder
        self.horizon = horizon
        d_model = d_traj + d_action
        self.proj = nn.Linear(2, d_traj)
        self.pos = nn.Parameter(torch.randn(horizon, d_traj) * 0.02)
        self.mlp = nn.Sequential(nn.Linear(6, d_action), nn.ReLU(), nn.Linear(d_action, d_action))
        if encoder == "transformer":
            layer = nn.TransformerEncoderLayer(d_model, heads, 2 * d_model, dropout, batch_first=True)
            self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        elif encoder == "lstm":
            self.encoder = nn.LSTM(d_model, d_model, layers, batch_first=True)
        else:
            self.encoder = nn.GRU(d_model, d_model, layers, batch_first=True)
        self.decode = nn.Linear(d_model, 2)

    def forward(self, c: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
        """Refined trajectory [B, T, 2] from ``c`` [B, T, 2] and ``U`` [B, 2, 3]."""
        if c.shape[1:] != (self.horizon, 2) or U.shape[1:] != (2, 3):
            raise ValueError(f"expected c [B, {self.horizon}, 2] and U [B, 2, 3], got {tuple(c.shape)}, {tuple(U.shape)}")
        traj = self.proj(c) + self.pos
        act = self.mlp(U.reshape(U.shape[0], 6)).unsqueeze(1).expand(-1, self.horizon, -1)
        h = torch.relu(torch.cat([traj, act], dim=-1))
        h = self.encoder(h)
        if isinstance(h, tuple):  # recurrent encoders return (output, state)
            h = h[0]
        return self.decode(h) + c


class IdentityRefiner(nn.Module):
    """The ``none`` ablation: ``c_hat = c`` (no parameters to train)."""

    kind = "none"

    def forward(self, c: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
        return c


def make_refiner(kind: str, horizon: int = 6, **kwargs) -> nn.Module:
    """Refinement head by name, one of :data:`REFINERS`."""
    if kind == "none":
        return IdentityRefiner()
    return RefinementHead(kind, horizon, **kwargs)

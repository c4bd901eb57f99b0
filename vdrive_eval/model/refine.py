"""Dynamics-guided refinement head (the paper's "Dynamics-guided Refinement" equation).

Notation: B batch, T waypoints (6 at 2 Hz), d_c trajectory width, d_u action width.
``c`` [B, T, 2] is the VLA's trajectory (ego frame, metres), ``U = [u_{t-1}, u_t]`` [B, 2, 3] the
asynchronous actions of the diffusion policy (steer, throttle, brake). The head computes

    c_hat = Decode(TransformerEncoder(ReLU([Proj(c) + E_pos, Tile(MLP(U))]))) + c

with ``[., .]`` concatenation along features, ``E_pos`` [T, d_c] learnable and ``Tile`` repeating the
action embedding [B, d_u] over the T waypoints. The residual form means a zero ``Decode`` returns
``c`` unchanged. The ``lstm`` and ``gru`` variants replace the TransformerEncoder by a recurrent
encoder over the T waypoints (paper Table 4b); ``none`` returns ``c``.

Extensions beyond the paper (``refine.model`` config keys; their defaults give the paper's form):

* ``base: "cv"``: the residual is added to a constant-velocity rollout of the current speed instead
  of ``c``: ``c_hat = Decode(...) + c_cv`` with ``c_cv[k] = (v k dt, 0)``, ``v`` the backward-only
  speed of the ego status (``dt`` = 0.5 s). ``c`` still enters through ``Proj(c)``. A zero
  ``Decode`` returns the constant-velocity rollout. Needs ``ego_status``.
* ``base: "motion"``: the same rollout at the speed read from the pixels instead
  (:mod:`vdrive_eval.model.motion`: the plane sweep between the camera sweep and its keyframe), which
  also joins ``U`` in the MLP (divided by 10 m/s). Needs ``data.camera_sweep``; sees no ego status, so
  a paper-input configuration may use it.
* ``ego_status: true``: the ego status ``e`` = (speed m/s, acceleration m/s^2, yaw rate rad/s, all
  from the current and the previous sample) joins ``U`` in the MLP: ``Tile(MLP([U, e / s_e]))``
  with ``s_e`` = :data:`EGO_SCALE`.
* ``command: true``: the VLA's predicted command ``n^t`` (one-hot) joins ``U`` in the MLP. With the
  config key ``refine.command_source: "navigation"`` it is the sample's driving command instead, the
  route input every nuScenes planner (UniAD, VAD, AD-MLP) and the ego-status MLP baseline take
  (:func:`navigation_command`); by default the annotated command is the VLA's target only.
* ``scale_m``: ``c`` is divided by it before ``Proj`` and ``Decode``'s output multiplied by it (a
  reparametrisation for the optimiser: the paper's form is ``scale_m = 1``, raw metres).

The config refuses ``ego_status`` / ``base: "cv"`` unless the VLA also sees the ego status
(``vla.ego_status``), so a paper-input configuration sees no ego status anywhere.
"""

from __future__ import annotations

import torch
from torch import nn

REFINERS = ("transformer", "lstm", "gru", "none")
BASES = ("vla", "cv", "motion")
#: divisor of (speed m/s, acceleration m/s^2, yaw rate rad/s) before the head's MLP
EGO_SCALE = (10.0, 3.0, 0.5)
#: seconds between waypoints (the camera world's 2 Hz)
STEP_S = 0.5


def cv_rollout(speed: torch.Tensor, horizon: int, step_s: float = STEP_S) -> torch.Tensor:
    """Constant-velocity rollout [B, T, 2] in the ego frame: ``(v k dt, 0)`` for k = 1..T."""
    t = torch.arange(1, horizon + 1, dtype=speed.dtype, device=speed.device) * step_s
    x = speed[:, None] * t[None]
    return torch.stack([x, torch.zeros_like(x)], dim=-1)


class RefinementHead(nn.Module):
    """``c_hat = Decode(Encoder(ReLU([Proj(c) + E_pos, Tile(MLP(U))]))) + c``.

    ``encoder``: ``transformer`` (the paper), ``lstm`` or ``gru`` (ablations). ``base``,
    ``ego_status``, ``command`` and ``scale_m``: the extensions of the module docstring.
    """

    def __init__(self, encoder: str = "transformer", horizon: int = 6, d_traj: int = 32,
                 d_action: int = 32, layers: int = 2, heads: int = 4, dropout: float = 0.0,
                 base: str = "vla", ego_status: bool = False, command: bool = False, scale_m: float = 1.0):
        super().__init__()
        if encoder not in REFINERS[:3]:
            raise ValueError(f"refinement encoder {encoder!r}: expected one of {REFINERS[:3]}")
        if base not in BASES:
            raise ValueError(f"refinement base {base!r}: expected one of {BASES}")
        if base == "cv" and not ego_status:
            raise ValueError("refinement base 'cv' needs ego_status (the rollout is the current speed's)")
        if not scale_m > 0:
            raise ValueError(f"scale_m must be > 0, got {scale_m}")
        self.kind = encoder
        self.horizon = horizon
        self.base, self.use_ego, self.use_command, self.scale = base, bool(ego_status), bool(command), float(scale_m)
        d_model = d_traj + d_action
        self.proj = nn.Linear(2, d_traj)
        self.pos = nn.Parameter(torch.randn(horizon, d_traj) * 0.02)
        self.use_motion = base == "motion"
        d_u = 6 + (3 if self.use_ego else 0) + (3 if self.use_command else 0) + (1 if self.use_motion else 0)
        self.mlp = nn.Sequential(nn.Linear(d_u, d_action), nn.ReLU(), nn.Linear(d_action, d_action))
        if encoder == "transformer":
            layer = nn.TransformerEncoderLayer(d_model, heads, 2 * d_model, dropout, batch_first=True)
            self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        elif encoder == "lstm":
            self.encoder = nn.LSTM(d_model, d_model, layers, batch_first=True)
        else:
            self.encoder = nn.GRU(d_model, d_model, layers, batch_first=True)
        self.decode = nn.Linear(d_model, 2)
        self.register_buffer("ego_scale", torch.tensor(EGO_SCALE), persistent=False)

    def forward(self, c: torch.Tensor, U: torch.Tensor, command: torch.Tensor | None = None,
                ego_status: torch.Tensor | None = None, motion_speed: torch.Tensor | None = None) -> torch.Tensor:
        """Refined trajectory [B, T, 2] from ``c`` [B, T, 2], ``U`` [B, 2, 3] and, when the head was
        built to use them, the VLA's ``command`` [B, 3] one-hot, ``ego_status`` [B, 3] and the
        speed read from the pixels ``motion_speed`` [B] (m/s)."""
        if c.shape[1:] != (self.horizon, 2) or U.shape[1:] != (2, 3):
            raise ValueError(f"expected c [B, {self.horizon}, 2] and U [B, 2, 3], got {tuple(c.shape)}, {tuple(U.shape)}")
        u = [U.reshape(U.shape[0], 6)]
        if self.use_ego:
            if ego_status is None or ego_status.shape != (c.shape[0], 3):
                raise ValueError("this refinement head needs ego_status [B, 3]")
            u.append(ego_status / self.ego_scale)
        if self.use_command:
            if command is None or command.shape != (c.shape[0], 3):
                raise ValueError("this refinement head needs the VLA's command [B, 3] (one-hot)")
            u.append(command.to(c.dtype))
        if self.use_motion:
            if motion_speed is None or motion_speed.shape != (c.shape[0],):
                raise ValueError("this refinement head needs motion_speed [B] (base 'motion')")
            u.append(motion_speed.to(c.dtype)[:, None] / 10.0)
        traj = self.proj(c / self.scale) + self.pos
        act = self.mlp(torch.cat(u, dim=-1)).unsqueeze(1).expand(-1, self.horizon, -1)
        h = torch.relu(torch.cat([traj, act], dim=-1))
        h = self.encoder(h)
        if isinstance(h, tuple):  # recurrent encoders return (output, state)
            h = h[0]
        if self.base == "vla":
            base = c
        else:
            speed = ego_status[:, 0] if self.base == "cv" else motion_speed
            base = cv_rollout(speed.to(c.dtype), self.horizon)
        return self.decode(h) * self.scale + base


class IdentityRefiner(nn.Module):
    """The ``none`` ablation: ``c_hat = c`` (no parameters to train)."""

    kind = "none"
    use_ego = use_command = use_motion = False

    def forward(self, c: torch.Tensor, U: torch.Tensor, command=None, ego_status=None, motion_speed=None) -> torch.Tensor:
        return c


def make_refiner(kind: str, horizon: int = 6, **kwargs) -> nn.Module:
    """Refinement head by name, one of :data:`REFINERS` (``none`` ignores the other arguments)."""
    if kind == "none":
        return IdentityRefiner()
    return RefinementHead(kind, horizon, **kwargs)


def navigation_command(cfg: dict, data):
    """The driving command [N] the head sees instead of the VLA's (``refine.command_source:
    "navigation"``), or None (the VLA's, the default)."""
    return data.command if cfg["refine"]["command_source"] == "navigation" else None


def refine_inputs(refiner: nn.Module, pred: dict, ego_status, device, motion_speed=None, command=None) -> dict:
    """Keyword inputs beyond ``(c, U)`` that ``refiner`` was built to use: the command (one-hot, of
    ``command`` [N] when given, else the VLA's ``pred["command"]``), the ego status [N, 3] and the
    speed read from the pixels [N] (numpy or torch)."""
    out = {}
    if getattr(refiner, "use_motion", False):
        if motion_speed is None:
            raise ValueError("this refinement head needs the motion speed (data.camera_sweep)")
        out["motion_speed"] = torch.as_tensor(motion_speed, dtype=torch.float32, device=device)
    if getattr(refiner, "use_command", False):
        cmd = pred["command"] if command is None else torch.as_tensor(command)
        out["command"] = torch.nn.functional.one_hot(cmd.long(), 3).float().to(device)
    if getattr(refiner, "use_ego", False):
        out["ego_status"] = torch.as_tensor(ego_status, dtype=torch.float32, device=device)
    return out

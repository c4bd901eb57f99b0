"""Vision-language-action model (VLA): interface, token layout, and a compact built-in transformer.

Notation: B batch, C x H x W image, N code cells of the scene tokenizer (CVQ-VAE), K codebook size,
T future waypoints (6 at 2 Hz), L output tokens, V vocabulary size.

Interface (the paper's VLA equation)::

    (z_seg^t, u^t, n^t, c^t) = VLA(I^{t-1}, u^{t-1}, n^{t-1})

:class:`VLA` is the plug-in point: the training stages (:mod:`vdrive_eval.model.stages.vla`), the
reward dataset and inference use nothing of a VLA but this Protocol (and ``torch.nn.Module``'s
``parameters`` / ``train`` / ``eval`` / ``to`` / ``state_dict`` / ``load_state_dict``), and
:func:`vdrive_eval.model.models.build_vla` picks the implementation from the config key
``vla.kind``. Inputs are one :class:`VLABatch`: ``image [B, C, H, W]`` float in [0, 1],
``prev_action [B, 3]``, ``prev_command [B, 3]`` one-hot, optional ``ego_status``. With the
``data.history_frames`` config key F > 1, ``image`` is ``[B, F*C, H, W]``: the current frame and the
F - 1 previous ones of the scene stacked on the channels (:func:`vdrive_eval.model.models.stack_frames`);
with ``data.camera_sweep`` each frame's C channels are its own and its camera sweep's (C = 6).
``ego_status`` is the optional status token's input: the ego status (``vla.ego_status``) and/or the
motion cost curve read from the pixels (``vla.motion``, :mod:`vdrive_eval.model.motion`).
A VLA offers

* ``layout``: its :class:`TokenLayout` (the output tokens, below);
* ``score(batch, outputs, sigma_bins)``: teacher-forced log-probabilities ``[B, L]`` of each output
  token sequence in ``outputs`` (each token normalised over its slot's id range) and, unless
  ``sigma_bins`` is None, the pre-training loss of ``outputs[0]`` against
  :meth:`TokenLayout.soft_targets` (:class:`TokenScores`), all from one pass where the model can
  (so DPO's chosen, rejected and SFT terms share one forward);
* ``token_loss(batch, targets, sigma_bins)`` and ``log_likelihood(batch, tokens) -> [B]`` (sum of
  the token log-probs), the same numbers as ``score``;
* ``reference_log_likelihood(batch, tokens) -> [B]`` without gradients: DPO's frozen reference,
  the model as it was at the last ``start_preference_stage()`` (a frozen copy for
  :class:`CompactVLA`, the adapter-disabled weights for the Hugging Face adapter, no second copy);
* ``decode(batch) -> VLAOutput``: constrained decoding, each slot restricted to its own id range.

:class:`vdrive_eval.model.hf_adapter.HFVLA` puts a ``transformers`` vision-language model behind
this protocol (``vla.kind: hf``).

Output tokens (:class:`TokenLayout`), one vocabulary of V ids split into ranges, L = N + 3 + 1 + 2T
slots in this order: N future scene codes (ids ``[0, K)``, the codebook added to the vocabulary),
steer / throttle / brake bins, the command (left, right, straight as in
:class:`vdrive_eval.types.Command`), then ``x_1, y_1, ..., x_T, y_T`` waypoint bins (ego frame, m).
Bins are uniform with centres at both range ends; values outside a range clip to its end bin.

The built-in :class:`CompactVLA` is a bidirectional transformer over image patch tokens, one token
for the previous action, one for the previous command, and L learned query tokens (each also given
an MLP embedding of the previous action and command, a short path from them to every slot); slot
``l``'s logits are restricted to its own id range. Its likelihood is the sum of the L token log-probs
(tokens are decoded in parallel, so they are conditionally independent given the input; a large
autoregressive VLA would sum the same per-token terms). ``decode`` gives codes and the command by
argmax and continuous values (actions, waypoints) by the expectation over the bin centres within
``decode_window`` bins of the most likely one (finer than a bin, and not pulled toward the middle of
the range by a spread distribution). Pre-training may use Gaussian soft targets over neighbouring
bins (:meth:`TokenLayout.soft_targets`), which tell the model that nearby bins are nearly right.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import torch
import torch.nn.functional as F
from torch import nn

#: command index order, the same as vdrive_eval.types.COMMANDS
COMMAND_NAMES = ("left", "right", "straight")


@dataclass
class VLAOutput:
    """One VLA prediction per sample.

    ``codes`` [B, N] long, ``action`` [B, 3] (steer [-1,1], throttle, brake [0,1]),
    ``command`` [B] long (index into :data:`COMMAND_NAMES`), ``trajectory`` [B, T, 2] ego metres.
    """

    codes: torch.Tensor
    action: torch.Tensor
    command: torch.Tensor
    trajectory: torch.Tensor

    @property
    def command_onehot(self) -> torch.Tensor:
        return F.one_hot(self.command, 3).float()


@dataclass
class VLABatch:
    """The inputs of one batch: ``image`` [B, F*C, H, W] in [0, 1], ``prev_action`` [B, 3],
    ``prev_command`` [B, 3] one-hot, ``ego_status`` [B, D] or None (an extension of CompactVLA)."""

    image: torch.Tensor
    prev_action: torch.Tensor
    prev_command: torch.Tensor
    ego_status: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.prev_action.shape[0])


@dataclass
class TokenScores:
    """What :meth:`VLA.score` returns: ``log_probs[i]`` [B, L], the log-probability of each token of
    ``outputs[i]`` (normalised over its slot's range); ``loss``, the soft-target cross-entropy of
    ``outputs[0]`` (mean over slots and samples), None when not asked for."""

    log_probs: tuple[torch.Tensor, ...]
    loss: torch.Tensor | None = None

    def log_likelihood(self, i: int = 0) -> torch.Tensor:
        """Sequence log-likelihood [B] of ``outputs[i]``: the sum of its token log-probs."""
        return self.log_probs[i].sum(-1)


@runtime_checkable
class VLA(Protocol):
    """The VLA plug-in point (module docstring); implementations are also ``torch.nn.Module``s."""

    layout: "TokenLayout"

    def score(self, batch: VLABatch, outputs: Sequence[torch.Tensor],
              sigma_bins: float | None = 0.0) -> TokenScores:
        """Teacher-forced token log-probs of each of ``outputs`` (token ids [B, L] each) and the
        pre-training loss of ``outputs[0]`` (None when ``sigma_bins`` is None)."""
        ...

    def token_loss(self, batch: VLABatch, targets: torch.Tensor, sigma_bins: float = 0.0) -> torch.Tensor:
        """Pre-training loss: cross-entropy of ``targets`` [B, L] against soft targets of
        ``sigma_bins`` bins (0: one-hot), mean over slots and samples."""
        ...

    def log_likelihood(self, batch: VLABatch, tokens: torch.Tensor) -> torch.Tensor:
        """Sequence log-likelihood [B] of ``tokens`` [B, L] (with gradients)."""
        ...

    def reference_log_likelihood(self, batch: VLABatch, tokens: torch.Tensor) -> torch.Tensor:
        """Sequence log-likelihood [B] under the frozen reference (no gradients)."""
        ...

    def start_preference_stage(self) -> None:
        """Freeze the model as it is now as the reference of :meth:`reference_log_likelihood`."""
        ...

    def decode(self, batch: VLABatch) -> VLAOutput:
        """Constrained decoding (each slot within its own id range) to codes, action, command, trajectory."""
        ...


def is_vla(model) -> bool:
    """True when ``model`` is a ``torch.nn.Module`` with every method of the :class:`VLA` protocol."""
    return isinstance(model, nn.Module) and isinstance(model, VLA)


@dataclass(frozen=True)
class TokenLayout:
    """Where each output lives in the token sequence and the vocabulary (see the module docstring)."""

    n_codes: int
    codebook_size: int
    horizon: int = 6
    action_bins: int = 21
    waypoint_bins: int = 193
    x_range_m: tuple[float, float] = (-2.0, 46.0)
    y_range_m: tuple[float, float] = (-24.0, 24.0)
    scale_with_step: bool = True
    decode_window: int = 3

    @property
    def length(self) -> int:
        return self.n_codes + 4 + 2 * self.horizon

    def slots(self) -> list[tuple[int, int]]:
        """``(first id, size)`` of every slot's vocabulary range, length L."""
        k, a, w = self.codebook_size, self.action_bins, self.waypoint_bins
        out = [(0, k)] * self.n_codes
        out += [(k, a), (k + a, a), (k + 2 * a, a), (k + 3 * a, 3)]
        x0, y0 = k + 3 * a + 3, k + 3 * a + 3 + w
        for _ in range(self.horizon):
            out += [(x0, w), (y0, w)]
        return out

    @property
    def vocab_size(self) -> int:
        return self.codebook_size + 3 * self.action_bins + 3 + 2 * self.waypoint_bins

    def value_ranges(self) -> list[tuple[float, float]]:
        """(low, high) of the continuous slots: steer, throttle, brake, then x_t, y_t per step.

        With ``scale_with_step`` the waypoint ranges of step t (1..T) are ``t / T`` times the
        configured ones (the range at the horizon), so near waypoints get finer bins.
        """
        out = [(-1.0, 1.0), (0.0, 1.0), (0.0, 1.0)]
        for t in range(1, self.horizon + 1):
            f = t / self.horizon if self.scale_with_step else 1.0
            out += [(self.x_range_m[0] * f, self.x_range_m[1] * f), (self.y_range_m[0] * f, self.y_range_m[1] * f)]
        return out

    def continuous_slots(self) -> list[int]:
        """Slot indices of the binned values, in :meth:`value_ranges` order."""
        n = self.n_codes
        return list(range(n, n + 3)) + list(range(n + 4, self.length))

    def soft_targets(self, tokens: torch.Tensor, sigma_bins: float) -> torch.Tensor:
        """Target distributions [B, L, V]: one-hot for codes and the command, a Gaussian of width
        ``sigma_bins`` over the neighbouring bins for binned values (0 = one-hot everywhere)."""
        b = tokens.shape[0]
        target = torch.zeros(b, self.length, self.vocab_size, device=tokens.device)
        target.scatter_(-1, tokens[..., None], 1.0)
        if sigma_bins <= 0:
            return target
        slots = self.slots()
        for slot in self.continuous_slots():
            start, size = slots[slot]
            centre = (tokens[:, slot] - start).float()[:, None]
            w = torch.exp(-0.5 * ((torch.arange(size, device=tokens.device)[None] - centre) / sigma_bins) ** 2)
            target[:, slot] = 0.0
            target[:, slot, start:start + size] = w / w.sum(-1, keepdim=True)
        return target

    def encode(self, codes: torch.Tensor, action: torch.Tensor, command: torch.Tensor,
               trajectory: torch.Tensor) -> torch.Tensor:
        """Token ids [B, L] from codes [B, N], action [B, 3], command [B] and trajectory [B, T, 2]."""
        b = codes.shape[0]
        if codes.shape[1] != self.n_codes or trajectory.shape[1:] != (self.horizon, 2):
            raise ValueError(f"codes {tuple(codes.shape)} / trajectory {tuple(trajectory.shape)} do not fit "
                             f"the layout (N={self.n_codes}, T={self.horizon})")
        slots = self.slots()
        values = torch.cat([action, trajectory.reshape(b, -1)], dim=1)
        bins = []
        for j, (lo, hi) in enumerate(self.value_ranges()):
            n = self.action_bins if j < 3 else self.waypoint_bins
            idx = torch.round((values[:, j] - lo) / (hi - lo) * (n - 1)).clamp(0, n - 1).long()
            bins.append(idx)
        cont = torch.stack(bins, dim=1)
        offsets = torch.tensor([s[0] for s in slots], device=codes.device)
        local = torch.cat([codes.long(), cont[:, :3], command.long()[:, None], cont[:, 3:]], dim=1)
        return local + offsets

    def allowed_mask(self, device=None) -> torch.Tensor:
        """[L, V] bool: which ids each slot may emit."""
        mask = torch.zeros(self.length, self.vocab_size, dtype=torch.bool, device=device)
        for i, (start, size) in enumerate(self.slots()):
            mask[i, start:start + size] = True
        return mask

    def decode(self, logits: torch.Tensor) -> VLAOutput:
        """Outputs from masked logits [B, L, V]: argmax for codes / command, expectation for values."""
        b = logits.shape[0]
        slots = self.slots()
        n = self.n_codes
        codes = logits[:, :n, :self.codebook_size].argmax(-1)
        cstart = slots[n + 3][0]
        command = logits[:, n + 3, cstart:cstart + 3].argmax(-1)
        values = []
        for slot, (lo, hi) in zip(self.continuous_slots(), self.value_ranges()):
            start, size = slots[slot]
            p = logits[:, slot, start:start + size].softmax(-1)
            if self.decode_window >= 0:  # expectation over the bins near the mode, not the whole range
                idx = torch.arange(size, device=logits.device)[None]
                near = (idx - p.argmax(-1, keepdim=True)).abs() <= self.decode_window
                p = p * near
                p = p / p.sum(-1, keepdim=True)
            centres = torch.linspace(lo, hi, size, device=logits.device)
            values.append(p @ centres)
        vals = torch.stack(values, dim=1)
        return VLAOutput(codes, vals[:, :3], command, vals[:, 3:].reshape(b, self.horizon, 2))


class CompactVLA(nn.Module):
    """Small transformer VLA over image patches, previous action and command (module docstring)."""

    def __init__(self, layout: TokenLayout, image_shape: tuple[int, int, int], patch: int = 8,
                 d_model: int = 64, layers: int = 2, heads: int = 4, dropout: float = 0.0,
                 ego_status_dim: int = 0):
        super().__init__()
        c, h, w = image_shape
        if h % patch or w % patch:
            raise ValueError(f"image {h}x{w} is not a multiple of the patch size {patch}")
        self.layout = layout
        self.image_shape = tuple(image_shape)
        self.patchify = nn.Conv2d(c, d_model, patch, stride=patch)
        n_patches = (h // patch) * (w // patch)
        self.patch_pos = nn.Parameter(torch.randn(n_patches, d_model) * 0.02)
        self.action_in = nn.Linear(3, d_model)
        self.command_in = nn.Linear(3, d_model)
        # optional extension beyond the paper's inputs: one token for the ego status (speed, ...)
        self.ego_status_dim = ego_status_dim
        self.status_in = nn.Linear(ego_status_dim, d_model) if ego_status_dim else None
        # every output query also receives the ego inputs directly (a short path from them to each slot)
        self.query_cond = nn.Sequential(nn.Linear(6 + ego_status_dim, d_model), nn.GELU(), nn.Linear(d_model, d_model))
        self.queries = nn.Parameter(torch.randn(layout.length, d_model) * 0.02)
        layer = nn.TransformerEncoderLayer(d_model, heads, 4 * d_model, dropout, batch_first=True,
                                           norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d_model)
        self.head = nn.Linear(d_model, layout.vocab_size)
        self.register_buffer("allowed", layout.allowed_mask(), persistent=False)

    def logits(self, image: torch.Tensor, prev_action: torch.Tensor, prev_command: torch.Tensor,
               ego_status: torch.Tensor | None = None) -> torch.Tensor:
        """Masked logits [B, L, V] (ids outside a slot's range are -inf).

        ``ego_status`` [B, ego_status_dim] is required exactly when the model was built with
        ``ego_status_dim > 0`` (an extension: the paper's VLA sees no ego status).
        """
        patches = self.patchify(image).flatten(2).transpose(1, 2) + self.patch_pos
        ego_tokens = [self.action_in(prev_action), self.command_in(prev_command.float())]
        if self.status_in is not None:
            if ego_status is None:
                raise ValueError("this VLA was built with an ego-status input; pass ego_status")
            ego_tokens.append(self.status_in(ego_status))
        ego = torch.stack(ego_tokens, dim=1)
        cond_in = [prev_action, prev_command.float()] + ([ego_status] if self.status_in is not None else [])
        queries = self.queries + self.query_cond(torch.cat(cond_in, dim=-1))[:, None]
        x = torch.cat([patches, ego, queries], dim=1)
        h = self.norm(self.encoder(x)[:, -self.layout.length:])
        return self.head(h).masked_fill(~self.allowed, float("-inf"))

    def forward(self, image, prev_action, prev_command, ego_status=None) -> torch.Tensor:
        """Masked logits [B, L, V] (the call DistributedDataParallel wraps)."""
        return self.logits(image, prev_action, prev_command, ego_status)

    def token_log_probs(self, image, prev_action, prev_command, tokens: torch.Tensor,
                        ego_status=None) -> torch.Tensor:
        """Log-probability [B, L] of each target token id in ``tokens`` [B, L]."""
        logp = self.logits(image, prev_action, prev_command, ego_status).log_softmax(-1)
        return logp.gather(-1, tokens[..., None]).squeeze(-1)

    # ------------------------------------------------------------------ the VLA protocol

    def score(self, batch: VLABatch, outputs: Sequence[torch.Tensor], sigma_bins: float | None = 0.0) -> TokenScores:
        """One forward pass for every output: the slots decode in parallel, so the logits do not
        depend on the output being scored (the protocol's ``score``)."""
        logp = self(batch.image, batch.prev_action, batch.prev_command, batch.ego_status).log_softmax(-1)
        logp = logp.masked_fill(~self.allowed, 0.0)
        log_probs = tuple(logp.gather(-1, t[..., None]).squeeze(-1) for t in outputs)
        loss = None
        if sigma_bins is not None:
            loss = -(self.layout.soft_targets(outputs[0], sigma_bins) * logp).sum(-1).mean()
        return TokenScores(log_probs, loss)

    def token_loss(self, batch: VLABatch, targets: torch.Tensor, sigma_bins: float = 0.0) -> torch.Tensor:
        """Token-generation pre-training loss: soft-target cross-entropy, mean over slots and samples."""
        return self.score(batch, [targets], sigma_bins).loss

    def log_likelihood(self, batch: VLABatch, tokens: torch.Tensor) -> torch.Tensor:
        """Sequence log-likelihood [B]: sum of the token log-probs (used by DPO)."""
        return self.score(batch, [tokens], None).log_likelihood(0)

    def start_preference_stage(self) -> None:
        """Keep a frozen copy of the weights as they are now as DPO's reference (not a submodule:
        it is in neither ``state_dict`` nor ``parameters``)."""
        self.__dict__["_reference"] = None  # not copied into the reference itself
        self.__dict__["_reference"] = frozen_copy(self)

    @torch.no_grad()
    def reference_log_likelihood(self, batch: VLABatch, tokens: torch.Tensor) -> torch.Tensor:
        ref = self.__dict__.get("_reference")
        if ref is None:
            raise RuntimeError("reference_log_likelihood before start_preference_stage()")
        logp = ref.logits(batch.image, batch.prev_action, batch.prev_command, batch.ego_status).log_softmax(-1)
        return logp.gather(-1, tokens[..., None]).squeeze(-1).sum(-1)

    @torch.no_grad()
    def decode(self, batch: VLABatch) -> VLAOutput:
        """Argmax / windowed expectation of each slot's logits, restricted to its range (:meth:`TokenLayout.decode`)."""
        return self.layout.decode(self.logits(batch.image, batch.prev_action, batch.prev_command, batch.ego_status))

    @torch.no_grad()
    def predict(self, image, prev_action, prev_command, ego_status=None) -> VLAOutput:
        """:meth:`decode` of the tensors given one by one."""
        return self.decode(VLABatch(image, prev_action, prev_command, ego_status))


def frozen_copy(model: nn.Module) -> nn.Module:
    """A frozen reference copy (eval mode, no gradients) for DPO."""
    ref = copy.deepcopy(model).eval()
    ref.requires_grad_(False)
    return ref

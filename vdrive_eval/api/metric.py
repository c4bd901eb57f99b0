"""``OpenLoopMetric``: open-loop evaluation inside a training loop, batch by batch, on one or many ranks.

The state is the predictions seen so far (sample token -> trajectory, heading), not running sums:
:meth:`OpenLoopMetric.compute` hands them to the same :func:`~vdrive_eval.openloop.evaluate.evaluate`
the command line runs, so every number equals ``vdrive-eval openloop`` on the same predictions, in
any batch size and order. Keeping the predictions (6,019 samples x 6 waypoints: 0.6 MB) rather
than sums is what makes that possible: the collision metrics need the ego footprint against every
agent box, and several protocols exclude samples or steps by rules that look at the whole
trajectory.

Under an initialised ``torch.distributed`` process group, ``compute`` gathers every rank's
predictions (``all_gather_object``: the state is small, of a different length on each rank, and
holds strings, which tensors cannot; it runs once per validation) and merges them in rank order,
so every rank evaluates the same set and returns the same result. A sample seen twice (the padding
``DistributedSampler`` adds so that every rank gets as many samples) counts once; two different
predictions for one sample are refused.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

import numpy as np

from vdrive_eval.api.arrays import to_numpy, token_list
from vdrive_eval.api.core import GroundTruthLike, ProtocolLike, _groundtruth, load_protocol
from vdrive_eval.errors import input_error
from vdrive_eval.io.files import MAX_ABS_VALUE
from vdrive_eval.io.formats import PRED_FORMAT, PRED_VERSION
from vdrive_eval.io.predictions import Predictions, check_known_tokens, predictions_from_dict
from vdrive_eval.openloop.evaluate import EvalResult
from vdrive_eval.openloop.protocol import DEFAULT_PROTOCOL
from vdrive_eval.types import FRAMES

if TYPE_CHECKING:
    import pandas as pd

#: two predictions of one sample closer than this (m for positions, rad for headings) are one prediction
#: (a GPU may give a sample's padding copy, computed in another batch, in other last bits)
DUPLICATE_TOLERANCE = 1e-3


class _Batch:
    """One validated update: tokens [B], trajectories [B, T, 2] and headings [B, T] (None: the update gave
    none, NaN throughout) as float64 copies, and the update each row came from (for messages)."""

    __slots__ = ("tokens", "trajectory", "heading", "origin")

    def __init__(self, tokens: list[str], trajectory: np.ndarray, heading: np.ndarray | None, origin: list[str]):
        self.tokens, self.trajectory, self.heading, self.origin = tokens, trajectory, heading, origin

    def headings(self) -> np.ndarray:
        """[B, T] headings, NaN where none was given."""
        if self.heading is None:
            return np.full(self.trajectory.shape[:2], np.nan)
        return self.heading

    def rows(self, idx: list[int]) -> "_Batch":
        """The rows ``idx`` of this batch."""
        at = np.asarray(idx, dtype=np.int64)
        return _Batch([self.tokens[i] for i in idx], self.trajectory[at],
                      None if self.heading is None else self.heading[at], [self.origin[i] for i in idx])


class _State:
    """The distinct predictions seen, in the order first seen (appended to only by :meth:`add`)."""

    def __init__(self, horizon: int) -> None:
        self.horizon = horizon
        self.tokens: list[str] = []
        self.parts: list[_Batch] = []
        self.where: dict[str, tuple[int, int]] = {}

    def __len__(self) -> int:
        return len(self.tokens)

    def add(self, batch: _Batch, tolerance: float, source: str) -> None:
        """Add ``batch``; a row repeating a sample already held (or earlier in the batch) within
        ``tolerance`` is dropped, one that differs raises and nothing is added."""
        where, toks = self.where, batch.tokens
        if not toks:
            return
        if (toks[0] in where if len(toks) == 1 else len(set(toks)) < len(toks) or any(map(where.__contains__, toks))):
            batch = self._distinct(batch, tolerance, source)
            if batch is None:
                return
            toks = batch.tokens
        k = len(self.parts)
        self.parts.append(batch)
        for row, tok in enumerate(toks):
            where[tok] = (k, row)
        self.tokens.extend(toks)

    def _distinct(self, batch: _Batch, tolerance: float, source: str) -> "_Batch | None":
        """The rows of ``batch`` not held yet (None if none), each repeat checked against its first copy."""
        keep: list[int] = []
        first: dict[str, int] = {}
        for i, tok in enumerate(batch.tokens):
            held = self.where.get(tok)
            if held is not None:
                part, row = self.parts[held[0]], held[1]
                _check_same(tok, batch, i, part, row, tolerance, source)
            elif tok in first:
                _check_same(tok, batch, i, batch, first[tok], tolerance, source)
            else:
                first[tok] = i
                keep.append(i)
        if not keep:
            return None
        return batch if len(keep) == len(batch.tokens) else batch.rows(keep)

    def arrays(self) -> tuple[list[str], np.ndarray, np.ndarray, list[str]]:
        """(tokens [K], trajectories [K, T, 2], headings [K, T], origins [K]) in the order first seen."""
        if not self.parts:
            return [], np.zeros((0, self.horizon, 2)), np.zeros((0, self.horizon)), []
        traj = np.concatenate([p.trajectory for p in self.parts])
        if all(p.heading is None for p in self.parts):
            head = np.full(traj.shape[:2], np.nan)
        else:
            head = np.concatenate([p.headings() for p in self.parts])
        return list(self.tokens), traj, head, [o for p in self.parts for o in p.origin]


#: below this sum of squares every value is within MAX_ABS_VALUE, rounding included (a quarter of the bound)
_FAST_SUM_SQUARES = (MAX_ABS_VALUE / 2.0) ** 2


def _plausible(values: np.ndarray) -> bool:
    """Every value finite and within ``MAX_ABS_VALUE``, as a predictions file requires. One dot product
    decides for every plausible batch (NaN and infinity make it NaN or infinite, which fails the
    comparison); the element-wise check runs only when it cannot."""
    if np.vdot(values, values) <= _FAST_SUM_SQUARES:
        return True
    return bool(np.abs(values).max(initial=0.0) <= MAX_ABS_VALUE)


def _check_same(tok: str, a: _Batch, i: int, b: _Batch, j: int, tolerance: float, source: str) -> None:
    """InputError unless row ``i`` of ``a`` and row ``j`` of ``b`` predict the same (within ``tolerance``)."""
    d = float(np.max(np.abs(a.trajectory[i] - b.trajectory[j])))
    if d > tolerance:
        raise input_error(f"two different trajectories for one sample: {a.origin[i]}'s differs from {b.origin[j]}'s by "
                          f"up to {d:.6g} m (a sample repeated, e.g. by DistributedSampler's padding, must be "
                          f"predicted alike, within {tolerance:g} m)", source, f"prediction '{tok}'", "trajectory")
    ha = np.full(a.trajectory.shape[1], np.nan) if a.heading is None else a.heading[i]
    hb = np.full(b.trajectory.shape[1], np.nan) if b.heading is None else b.heading[j]
    given_a, given_b = ~np.isnan(ha), ~np.isnan(hb)
    if (given_a != given_b).any():
        raise input_error(f"two different predictions for one sample: {a.origin[i]} gives a heading where "
                          f"{b.origin[j]} gives none, or the other way round", source, f"prediction '{tok}'", "heading")
    dh = float(np.max(np.abs(ha[given_a] - hb[given_a]), initial=0.0))
    if dh > tolerance:
        raise input_error(f"two different headings for one sample: {a.origin[i]}'s differs from {b.origin[j]}'s by up "
                          f"to {dh:.6g} rad (within {tolerance:g} rad required)", source, f"prediction '{tok}'", "heading")


def _process_group_size(group: Any) -> int:
    """The world size of an initialised ``torch.distributed`` process group, or 0 without one (torch never
    imported here: without it loaded there is no process group)."""
    torch = sys.modules.get("torch")
    if torch is None or not torch.distributed.is_available() or not torch.distributed.is_initialized():
        return 0
    return int(torch.distributed.get_world_size(group))


class OpenLoopMetric:
    """Open-loop planning metrics accumulated over batches, as ``vdrive-eval openloop`` computes them.

    ```python
    metric = OpenLoopMetric(load_groundtruth(), "vdrive")
    for batch in val_loader:
        metric.update(batch["token"], model(batch["features"]))   # [B] tokens, [B, 6, 2] positions
    result = metric.compute()      # on every rank the same: result.summary, result.metrics
    metric.reset()
    ```

    Args:
        gt: the ground truth (a :class:`GroundTruth`, a ground-truth file, or None for the embedded
            default); every updated token must be one of its samples.
        protocol: a :class:`Protocol`, a preset name (``vdrive``, ``uniad``, ``vad@1``, ...) or a
            protocol file.
        frame: the frame of the trajectories given to :meth:`update`: ``ego`` (x forward, y left,
            rear axle; the default) or ``lidar_top`` (UniAD / VAD's); converted as the command line
            converts a predictions file.
        method: the method name the summary carries.
        allow_missing: evaluate whatever samples were updated and report the rest as excluded;
            otherwise :meth:`compute` refuses a ground truth sample without a prediction, as
            ``vdrive-eval openloop`` does without ``--allow-missing``.
        sync_on_compute: under an initialised ``torch.distributed`` process group, gather every
            rank's predictions in :meth:`compute` (every rank must call it); False evaluates this
            rank's alone.
        process_group: the ``torch.distributed`` group to gather over (default: the whole world).
        duplicate_tolerance: two predictions of one sample within this many metres (and radians,
            for headings) are one; the first seen (lowest rank, earliest update) is kept.

    Raises:
        VdriveEvalError: an unknown protocol, or a ground truth the protocol cannot score.
    """

    def __init__(self, gt: GroundTruthLike = None, protocol: ProtocolLike = DEFAULT_PROTOCOL, *, frame: str = "ego",
                 method: str = "OpenLoopMetric", allow_missing: bool = False, sync_on_compute: bool = True,
                 process_group: Any = None, duplicate_tolerance: float = DUPLICATE_TOLERANCE) -> None:
        self.source = "OpenLoopMetric"
        if frame not in FRAMES:
            raise input_error(f"unknown frame {frame!r}, expected one of {FRAMES}", self.source, field="frame")
        if not isinstance(method, str):
            raise input_error(f"expected a method name (a string), got {type(method).__name__}", self.source,
                              field="method")
        if isinstance(duplicate_tolerance, bool) or not isinstance(duplicate_tolerance, (int, float)) \
                or not 0 <= duplicate_tolerance < float("inf"):
            raise input_error(f"expected a finite number >= 0, got {duplicate_tolerance!r}", self.source,
                              field="duplicate_tolerance")
        self.gt = _groundtruth(gt)
        self.protocol = load_protocol(protocol)
        self.protocol.check_timing(self.gt.horizon, self.gt.dt_s, self.gt.source)
        self.frame = frame
        self.method = method
        self.allow_missing = bool(allow_missing)
        self.sync_on_compute = bool(sync_on_compute)
        self.process_group = process_group
        self.duplicate_tolerance = float(duplicate_tolerance)
        self._index = self.gt.index()
        self._horizon = self.gt.horizon
        self._state = _State(self.gt.horizon)
        self._updates = 0

    def __len__(self) -> int:
        """The number of distinct samples this rank holds predictions for."""
        return len(self._state)

    def __repr__(self) -> str:
        return (f"OpenLoopMetric(protocol={self.protocol.label}, ground truth {self.gt.source!r}, "
                f"{len(self)} of {len(self.gt)} samples)")

    # ------------------------------------------------------------------ update

    def update(self, tokens: Any, trajectories: Any, headings: Any = None) -> None:
        """Add a batch of predictions.

        Args:
            tokens: B sample tokens (a list or tuple of str, as a DataLoader collates them, or a 1-D
                array of str).
            trajectories: [B, T, 2] predicted positions (m) in the metric's ``frame``, T the ground
                truth's horizon (6): a numpy array, nested lists or a torch tensor on any device and
                of any real dtype (detached and copied to the CPU as float64).
            headings: optional [B, T] headings (rad) of the predicted footprints; without them the
                protocol's heading rule applies (as for a predictions file without ``heading``).

        Raises:
            VdriveEvalError: wrong shapes, NaN or infinite numbers, booleans or complex numbers, an
                unknown token, or a sample predicted differently before; the message is the command
                line's for the same predictions in a file, and the state is left as it was.
        """
        origin = f"update {self._updates + 1}"
        batch = self._plain_batch(tokens, trajectories, headings, origin)
        if batch is None:  # anything but the usual batch: the general path, with its messages
            batch = self._batch(tokens, trajectories, headings, origin)
        self._state.add(batch, self.duplicate_tolerance, self.source)
        self._updates += 1

    def _plain_batch(self, tokens: Any, trajectories: Any, headings: Any, origin: str) -> _Batch | None:
        """The usual update (a list of known str tokens, a real [B, T, 2] numpy array or CPU-readable
        tensor, no headings, every value plausible) validated in one pass, or None for any other,
        which :meth:`_batch` then accepts or refuses. What this accepts, :meth:`_batch` accepts alike."""
        if headings is not None or type(tokens) is not list:
            return None
        traj = trajectories
        if type(traj) is not np.ndarray:
            torch = sys.modules.get("torch")
            if torch is None or type(traj) is not torch.Tensor:
                return None
            try:
                traj = traj.numpy(force=True)
            except (TypeError, RuntimeError, NotImplementedError):  # bfloat16 (no numpy dtype), meta, quantized
                return None
        if traj.shape != (len(tokens), self._horizon, 2) or traj.dtype.kind not in "fiu" or not tokens:
            return None
        index = self._index
        for t in tokens:
            if type(t) is not str or t not in index:
                return None
        out = traj.astype(np.float64)  # a copy: the caller may reuse its buffer
        if not np.vdot(out, out) <= _FAST_SUM_SQUARES:  # see _plausible; anything else takes the general path
            return None
        return _Batch(list(tokens), out, None, [origin] * len(tokens))

    def _batch(self, tokens: Any, trajectories: Any, headings: Any, origin: str) -> _Batch:
        """Validate one update (nothing stored): the checks and messages of a predictions file."""
        src, t = self.source, self._horizon
        toks = token_list(tokens, src)
        b = len(toks)
        traj = trajectories if type(trajectories) is np.ndarray else to_numpy(trajectories, src, "trajectories")
        head = None if headings is None else to_numpy(headings, src, "headings")
        out_traj = out_head = None
        if traj.dtype.kind in "fiu" and traj.shape == (b, t, 2) and (
                head is None or (head.dtype.kind in "fiu" and head.shape == (b, t))):
            out_traj = traj.astype(np.float64)  # a copy: the caller may reuse its buffer
            out_head = None if head is None else head.astype(np.float64)
            if not (_plausible(out_traj) and (out_head is None or _plausible(out_head))):
                out_traj = None
        if out_traj is None:
            self._explain(toks, traj, head)
            raise input_error("cannot be read as predictions", src, field="trajectories")  # not reached
        if not all(map(self._index.__contains__, toks)):
            check_known_tokens(toks, self._index, self.gt.source, src)
        return _Batch(toks, out_traj, out_head, [origin] * b)

    def _explain(self, tokens: list[str], traj: np.ndarray, head: np.ndarray | None) -> None:
        """Raise the predictions file's message for the first row of a refused batch."""
        src, t, b = self.source, self.gt.horizon, len(tokens)
        if traj.ndim == 0 or traj.shape[0] != b:
            raise input_error(f"has shape {traj.shape}, expected ({b}, {t}, 2): one trajectory per token",
                              src, field="trajectories")
        if head is not None and (head.ndim == 0 or head.shape[0] != b):
            raise input_error(f"has shape {head.shape}, expected ({b}, {t}): one row of headings per token",
                              src, field="headings")
        for i, tok in enumerate(tokens):
            rec: dict[str, Any] = {"trajectory": traj[i]}
            if head is not None:
                rec["heading"] = head[i]
            predictions_from_dict({"format": PRED_FORMAT, "version": PRED_VERSION, "frame": self.frame,
                                   "method": self.method, "predictions": {tok: rec}}, src, horizon=t)

    # ------------------------------------------------------------------ compute

    def _gathered(self) -> _State:
        """This rank's state, or (under ``torch.distributed``) every rank's merged in rank order."""
        world = _process_group_size(self.process_group) if self.sync_on_compute else 0
        if world <= 1:
            return self._state
        import torch.distributed as dist  # noqa: PLC0415  (loaded: a process group exists)

        tokens, traj, head, origin = self._state.arrays()
        everyone: list[Any] = [None] * world
        dist.all_gather_object(everyone, (tokens, traj, head, origin), group=self.process_group)
        merged = _State(self.gt.horizon)
        for rank, (toks, tr, hd, org) in enumerate(everyone):
            if toks:
                merged.add(_Batch(toks, tr, hd, [f"rank {rank} {o}" for o in org]), self.duplicate_tolerance,
                           self.source)
        return merged

    def predictions(self) -> Predictions:
        """The predictions held (gathered from every rank under ``torch.distributed``), as a
        :class:`Predictions` object (e.g. for :func:`vdrive_eval.compare`)."""
        return self._as_predictions(self._gathered())

    def _as_predictions(self, state: _State) -> Predictions:
        tokens, traj, head, _ = state.arrays()
        return Predictions(source=self.source, method=self.method, frame=self.frame,
                           tokens=np.array(tokens, dtype=object), trajectory=traj, heading=head, records={},
                           meta={})

    def _evaluate(self, state: _State) -> EvalResult:
        from vdrive_eval.openloop.evaluate import evaluate  # noqa: PLC0415

        if len(state) == 0:
            raise input_error("holds no predictions: call update() before compute()", self.source)
        return evaluate(self._as_predictions(state), self.gt, self.protocol, allow_missing=self.allow_missing)

    def compute(self) -> EvalResult:
        """Evaluate every prediction updated so far (on all ranks: a collective call).

        Returns:
            The ``EvalResult`` of :func:`vdrive_eval.evaluate` on these predictions: ``.summary`` (the
            dict ``vdrive-eval openloop --format json`` writes; ``method`` and ``predictions`` name
            this metric), ``.metrics`` (headline metric key -> value), ``.per_sample``.

        Raises:
            VdriveEvalError: no predictions at all, samples without a prediction (unless
                ``allow_missing``), or two ranks predicting one sample differently (on every rank alike).
        """
        return self._evaluate(self._gathered())

    def per_sample(self) -> "pd.DataFrame":
        """One row per ground-truth sample (token, scene, command, exclusion, per-step values):
        ``compute().per_sample`` (a collective call under ``torch.distributed``, like :meth:`compute`)."""
        return self.compute().per_sample

    def reset(self) -> None:
        """Forget every prediction (e.g. before the next epoch's validation)."""
        self._state = _State(self.gt.horizon)
        self._updates = 0

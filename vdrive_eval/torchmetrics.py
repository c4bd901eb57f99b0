"""``OpenLoopMetric`` as a ``torchmetrics.Metric`` (needs the ``torchmetrics`` extra).

The same numbers as :class:`vdrive_eval.OpenLoopMetric` (and so as ``vdrive-eval openloop``), with
torchmetrics' machinery: ``update`` / ``compute`` / ``reset``, syncing across ranks through its own
``dist_sync_fn``, ``MetricCollection``, Lightning's ``self.log_dict``. The states are tensors, so that
torchmetrics can gather them: each prediction's ground-truth row (int64), its trajectory and
heading (float64; NaN: no heading) and where it came from (rank, update). ``compute`` rebuilds the
predictions from the gathered rows in rank order and evaluates them as the plain metric does:
a sample repeated by ``DistributedSampler``'s padding counts once, two different predictions of
one sample are refused on every rank alike.

``compute()`` returns the headline metrics as a dict of 0-d float64 tensors (NaN where a metric
is not computable); the whole result, with ``summary`` and ``per_sample``, is :attr:`OpenLoopMetric.result`.
``forward`` (``metric(tokens, trajectories)``) only updates: one batch's open-loop metrics are not
a number anyone reports.
"""

from __future__ import annotations

from typing import Any

try:
    import torch
    from torchmetrics import Metric
    from torchmetrics.utilities import dim_zero_cat
except ImportError as exc:  # pragma: no cover - exercised by tests/api/test_without_torch.py
    raise ImportError(f"vdrive_eval.torchmetrics needs torch and torchmetrics ({exc}): "
                      "pip install 'vdrive-eval[torchmetrics]' (from a clone: pip install -e '.[torchmetrics]')") from None

import numpy as np

from vdrive_eval.api.core import GroundTruthLike, ProtocolLike
from vdrive_eval.api.metric import DUPLICATE_TOLERANCE, OpenLoopMetric as _PlainMetric, _Batch, _State
from vdrive_eval.openloop.evaluate import EvalResult
from vdrive_eval.openloop.protocol import DEFAULT_PROTOCOL

__all__ = ["OpenLoopMetric"]


class OpenLoopMetric(Metric):
    """Open-loop planning metrics as a ``torchmetrics.Metric``; the arguments are those of
    :class:`vdrive_eval.OpenLoopMetric`, and any other keyword goes to ``torchmetrics.Metric``
    (``dist_sync_fn``, ``process_group``, ``sync_on_compute``, ...).

    ```python
    from vdrive_eval.torchmetrics import OpenLoopMetric

    metric = OpenLoopMetric(gt, "vdrive")
    metric.update(batch["token"], model(batch["features"]))
    values = metric.compute()        # {"l2_avg_m": tensor(0.42, dtype=torch.float64), ...}
    metric.result.summary            # the dict of `vdrive-eval openloop --format json`
    ```
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    rows: Any
    trajectories: Any
    headings: Any
    origins: Any

    def __init__(self, gt: GroundTruthLike = None, protocol: ProtocolLike = DEFAULT_PROTOCOL, *, frame: str = "ego",
                 method: str = "OpenLoopMetric", allow_missing: bool = False,
                 duplicate_tolerance: float = DUPLICATE_TOLERANCE, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # validates every update and holds this rank's distinct predictions (never synced itself)
        self._plain = _PlainMetric(gt, protocol, frame=frame, method=method, allow_missing=allow_missing,
                                   sync_on_compute=False, duplicate_tolerance=duplicate_tolerance)
        self.result: EvalResult | None = None
        for name in ("rows", "trajectories", "headings", "origins"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    @property
    def gt(self) -> Any:
        """The ground truth the metric scores on."""
        return self._plain.gt

    @property
    def protocol(self) -> Any:
        """The protocol the metric scores under."""
        return self._plain.protocol

    def update(self, tokens: Any, trajectories: Any, headings: Any = None) -> None:
        """Add a batch: as :meth:`vdrive_eval.OpenLoopMetric.update` (the same checks and messages; a
        refused update changes nothing)."""
        plain = self._plain
        batch = plain._batch(tokens, trajectories, headings, f"update {plain._updates + 1}")
        plain._state.add(batch, plain.duplicate_tolerance, plain.source)
        plain._updates += 1
        rank = torch.distributed.get_rank() if torch.distributed.is_available() and torch.distributed.is_initialized() else 0
        n = len(batch.tokens)
        self.rows.append(torch.as_tensor([plain._index[t] for t in batch.tokens], dtype=torch.int64, device=self.device))
        self.trajectories.append(torch.as_tensor(batch.trajectory, dtype=torch.float64, device=self.device))
        self.headings.append(torch.as_tensor(batch.headings(), dtype=torch.float64, device=self.device))
        self.origins.append(torch.as_tensor([[rank, plain._updates]] * n, dtype=torch.int64,
                                            device=self.device).reshape(n, 2))

    def compute(self) -> dict[str, torch.Tensor]:
        """The headline metrics of every prediction (gathered by torchmetrics from every rank)."""
        plain = self._plain
        state = _State(plain.gt.horizon)
        if len(self.rows):
            rows = dim_zero_cat(self.rows).cpu().numpy()
            origins = dim_zero_cat(self.origins).cpu().numpy().reshape(-1, 2)
            tokens = [str(plain.gt.tokens[i]) for i in rows]
            state.add(_Batch(tokens, dim_zero_cat(self.trajectories).cpu().numpy().reshape(len(rows), -1, 2),
                             dim_zero_cat(self.headings).cpu().numpy().reshape(len(rows), -1),
                             [f"rank {r} update {u}" for r, u in origins]), plain.duplicate_tolerance, plain.source)
        self.result = plain._evaluate(state)
        return {k: torch.tensor(np.nan if v is None else v, dtype=torch.float64) for k, v in self.result.metrics.items()}

    def forward(self, *args: Any, **kwargs: Any) -> None:  # type: ignore[override]
        """Only :meth:`update` (one batch's metrics mean nothing on their own)."""
        self.update(*args, **kwargs)

    def reset(self) -> None:
        """Forget every prediction."""
        super().reset()
        self._plain.reset()
        self.result = None

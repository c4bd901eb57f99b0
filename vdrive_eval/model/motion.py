"""Motion from pixels: how far the ground moved between a camera sweep and its keyframe (plane sweep).

A single frame cannot show speed; two frames a fraction of a second apart can, but a small network
trained on a few hundred samples does not find the motion by itself (``reports/model/speed_from_pixels.md``:
a CNN on the keyframe and its sweep stacked reads no more speed than a constant). This module gives
the model the geometric prior every visual-odometry front end uses: with the camera's calibration
known (the dataset's ``calibrated_sensor``), a forward displacement ``d`` of the ego maps the ground
seen in the sweep onto the ground seen in the keyframe. For K candidate displacements the keyframe
and the sweep are both resampled on one ground grid in the ego frame (ahead 3-9 m, +-5 m across),
the keyframe at ``(x - d, y)`` and the sweep at ``(x, y)``, and compared (mean absolute colour
difference over the points both images see). The K costs form the *motion cost curve*; its minimum
(refined by a parabola through its neighbours) divided by the sweep's offset is the speed estimate.

Only pixels and the camera's calibration go in: no ego status, no pose, nothing from the future.
Rotation between the two frames (at most a few hundredths of a radian in 1/12 s) and the agents'
own motion are ignored; the learned parts downstream see the whole curve, not only its minimum.

Public API
    ``PlaneSweep(camera, sweep_s, shifts_m=None)``: ``costs(key, sweep) -> [N, K]``,
    ``features(costs) -> [N, K]`` (each curve scaled to [0, 1]), ``speed(costs) -> [N]`` (m/s)
    ``motion_of(data) -> (features [N, K], speed [N])`` for a :class:`~vdrive_eval.model.data.ModelData`
    with camera sweeps
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from vdrive_eval.geometry.camera import PinholeCamera

#: candidate forward displacements (m) between the sweep and its keyframe: 0 .. 2 m in 5 cm steps
#: (up to 24 m/s at 1/12 s)
DEFAULT_SHIFTS_M = np.round(np.arange(0.0, 2.0001, 0.05), 4)
#: the ground grid (ego frame, m): ahead, across
GRID_X_M = (3.0, 9.0, 0.05)
GRID_Y_M = (-5.0, 5.0, 0.25)


class PlaneSweep:
    """The plane-sweep matcher of one camera (module docstring)."""

    def __init__(self, camera: PinholeCamera, sweep_s: float, shifts_m: np.ndarray | None = None):
        if not sweep_s > 0:
            raise ValueError(f"sweep_s must be > 0, got {sweep_s!r}")
        self.camera = camera
        self.sweep_s = float(sweep_s)
        self.shifts = np.asarray(DEFAULT_SHIFTS_M if shifts_m is None else shifts_m, dtype=np.float64)
        xs = np.arange(GRID_X_M[0], GRID_X_M[1] + 1e-9, GRID_X_M[2])
        ys = np.arange(GRID_Y_M[0], GRID_Y_M[1] + 1e-9, GRID_Y_M[2])
        ground = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)  # [P, 2]
        w, h = camera.width, camera.height

        def grid_of(points: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
            uv = camera.project_ego_ground(points)
            ok = camera.in_image(uv) & np.isfinite(uv).all(axis=-1)
            uv = np.where(ok[:, None], uv, 0.0)
            # grid_sample's normalised coordinates (align_corners=False: -1 and 1 are the outer pixel edges)
            g = np.stack([uv[:, 0] / w * 2 - 1, uv[:, 1] / h * 2 - 1], axis=-1)
            return torch.as_tensor(g, dtype=torch.float32), ok

        self.sweep_grid, sweep_ok = grid_of(ground)
        key = [grid_of(ground - np.array([d, 0.0])) for d in self.shifts]
        self.key_grid = torch.stack([g for g, _ in key])                          # [K, P, 2]
        self.valid = torch.as_tensor(np.stack([ok & sweep_ok for _, ok in key]))  # [K, P]

    @torch.no_grad()
    def costs(self, key: np.ndarray, sweep: np.ndarray, batch: int = 64) -> np.ndarray:
        """Cost curves [N, K]: mean |keyframe(x - d_k, y) - sweep(x, y)| over the ground grid, images
        [N, C, H, W] in [0, 1]; NaN where no grid point is seen by both."""
        k, p = self.valid.shape
        out = []
        n_valid = self.valid.sum(1).clamp(min=1).float()
        for s in range(0, len(key), batch):
            kb = torch.as_tensor(key[s:s + batch], dtype=torch.float32)
            sb = torch.as_tensor(sweep[s:s + batch], dtype=torch.float32)
            b = len(kb)
            ref = F.grid_sample(sb, self.sweep_grid.expand(b, 1, p, 2), align_corners=False)       # [B, C, 1, P]
            moved = F.grid_sample(kb, self.key_grid.reshape(1, k, p, 2).expand(b, k, p, 2),
                                  align_corners=False)                                            # [B, C, K, P]
            diff = (moved - ref).abs().mean(1)                                                    # [B, K, P]
            out.append((diff * self.valid).sum(-1) / n_valid)
        cost = torch.cat(out).numpy().astype(np.float64)
        cost[:, ~self.valid.any(1).numpy()] = np.nan
        return cost

    @staticmethod
    def features(costs: np.ndarray) -> np.ndarray:
        """Each cost curve scaled to [0, 1] (its minimum 0, its maximum 1), float32 [N, K]."""
        # an unseen shift (NaN) counts as the row's own worst cost: the row's features do not depend on
        # the other samples of the batch
        c = np.asarray(costs, dtype=np.float64)
        seen = np.isfinite(c)
        worst = np.where(seen, c, -np.inf).max(1, keepdims=True)
        c = np.where(seen, c, np.where(np.isfinite(worst), worst, 0.0))
        lo, hi = c.min(1, keepdims=True), c.max(1, keepdims=True)
        return ((c - lo) / np.maximum(hi - lo, 1e-9)).astype(np.float32)

    def speed(self, costs: np.ndarray) -> np.ndarray:
        """Speed estimate [N] (m/s): the cost curve's minimum, refined by a parabola through it and its
        two neighbours, divided by the sweep's offset."""
        c = np.nan_to_num(costs, nan=np.inf)
        j = np.argmin(c, axis=1)
        k = c.shape[1]
        inner = (j > 0) & (j < k - 1)
        jj = np.clip(j, 1, k - 2)
        rows = np.arange(len(c))
        a, b, d = c[rows, jj - 1], c[rows, jj], c[rows, jj + 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            off = 0.5 * (a - d) / (a - 2 * b + d)
        off = np.where(inner & np.isfinite(off), np.clip(off, -0.5, 0.5), 0.0)
        step = np.interp(j + off, np.arange(k), self.shifts)
        return (step / self.sweep_s).astype(np.float32)


def plane_sweep_for(data) -> PlaneSweep:
    """The matcher of ``data``'s camera: the camera world's calibration and sweep offset, or (random
    development data) a front camera of the images' size and nuScenes' 1/12 s."""
    world = data.extras.get("world")
    if world is not None:
        return PlaneSweep(world.camera, float(world.index["sweep_s"]))
    _, h, w = data.image_shape
    return PlaneSweep(PinholeCamera.front(width=w, height=h), 1.0 / 12.0)


def motion_of(data) -> tuple[np.ndarray, np.ndarray]:
    """(features [N, K], speed [N]) of every sample of ``data`` from its keyframe and camera sweep."""
    if data.sweep_image is None:
        raise ValueError("motion features need the camera sweeps (ModelData.sweep_image)")
    ps = plane_sweep_for(data)
    costs = ps.costs(data.image, data.sweep_image)
    return ps.features(costs), ps.speed(costs)

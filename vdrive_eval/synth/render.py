"""Front-camera rendering of the synthetic world: RGB image, segmentation, object mask.

Pure numpy + shapely (no torch, no OpenGL). The camera is a :class:`~vdrive_eval.geometry.camera.PinholeCamera`.

Method (exact with respect to the world geometry, which the tests check):

* Every pixel centre below the horizon is back-projected once onto the ground plane ``z = 0`` in
  the ego frame (up to ``max_range_m``); per frame those points are moved into the global frame by
  the ego pose ``(x, y, yaw)``.
* **drivable** (segmentation channel 0) = the pixel's ground point lies in the union of the road
  network's drivable outlines (roads, shoulders, junctions).
* **lane_border** (channel 1) = the ground point lies within ``half_width`` of a painted lane border
  (types ``solid``, ``dashed``, ``double_solid``; ``none`` is virtual and unpainted). Dashed borders
  are painted 3 m on, 6 m off. The half-width is ``max(0.1 m, half the pixel's ground footprint)``
  (the smaller of its extents across and along the view) rounded up to one of the levels
  ``BORDER_LEVELS_M`` (at most 0.8 m), so that distant lines stay about one pixel wide instead of
  vanishing between pixel centres. Only drivable pixels can be borders (lines are painted on the
  road).
* Agents (3-D boxes from the annotations) are drawn into the RGB image and the ``objects`` mask by
  projecting their 8 corners and filling the convex hull, far to near. They do not cut the
  segmentation: drivable area and borders are the road surface, also under a vehicle.
* Colours: sky above the horizon, grass, grey road, white (solid/dashed) or yellow (double_solid)
  borders, agents by category, blended toward a haze colour with distance.
* Ground texture (``texture=True``, the default): the ground's colour is modulated by a fixed
  pattern in *global* coordinates (:func:`ground_texture`: value noise of 0.5 m and 2 m cells, worn
  asphalt and patchy grass), so that it stays put as the camera moves and the motion between two
  frames shows the ego's speed even where the lane lines are solid. Its amplitude fades where a
  pixel's ground footprint outgrows the pattern's cells (no shimmer far away). The segmentation and
  the object mask do not depend on it.

Public API
    ``SceneGeometry.from_network(network)`` (any object with ``drivable_polygons()`` and ``lanes()``
    whose lanes have ``left_border``/``right_border`` [M, 2] and ``*_border_type``), or
    ``SceneGeometry(drivable_polygons, borders=[(points [M, 2], type), ...])``
    ``AgentBox(center [3] global m, wlh [3] m, yaw rad, category str)``
    ``FrameRenderer(camera, max_range_m=80).render(geometry, ego_pose (x, y, yaw), agents)``
    -> ``RenderedFrame(rgb uint8 [H, W, 3], seg bool [2, H, W] (drivable, lane_border), objects bool [H, W])``
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np
import shapely
import shapely.ops
from matplotlib.path import Path as MplPath

from vdrive_eval.geometry.camera import PinholeCamera

SEG_CHANNELS = ("drivable", "lane_border")
PAINTED_TYPES = ("solid", "dashed", "double_solid")
DASH_ON_M, DASH_OFF_M = 3.0, 6.0
BORDER_MIN_HALF_WIDTH_M = 0.1
#: Buffer half-widths (m) a border may be drawn with; a pixel uses the smallest one >= its need.
BORDER_LEVELS_M = (0.1, 0.2, 0.4, 0.8)

SKY_TOP = np.array([110, 160, 225], dtype=np.float64)
SKY_HORIZON = np.array([200, 220, 240], dtype=np.float64)
HAZE = np.array([195, 205, 215], dtype=np.float64)
GRASS = np.array([70, 120, 55], dtype=np.float64)
ROAD = np.array([85, 85, 90], dtype=np.float64)
WHITE = np.array([235, 235, 235], dtype=np.float64)
YELLOW = np.array([230, 190, 40], dtype=np.float64)
#: ground colour of each class index (0 grass, 1 road, 2 white, 3 yellow) [4, 3]
GROUND_COLOURS = np.stack([GRASS, ROAD, WHITE, YELLOW])


#: ground texture: (cell size m, weight) of each value-noise octave, and the amplitude per ground class
TEXTURE_OCTAVES = ((0.5, 0.6), (2.0, 0.4))
TEXTURE_AMPLITUDE = np.array([0.22, 0.16, 0.06, 0.06])  # grass, road, white, yellow


def _lattice(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    """A fixed pseudo-random value in [-1, 1) per integer lattice point (integer hash, no RNG state)."""
    with np.errstate(over="ignore"):  # the int64 products wrap on purpose
        h = (np.asarray(i, np.int64) * 73856093) ^ (np.asarray(j, np.int64) * 19349663) ^ (salt * 83492791)
        h = (h ^ (h >> 13)) * 1274126177
        h = h ^ (h >> 16)
    return (h & 0xFFFF).astype(np.float64) / 32768.0 - 1.0


def ground_texture(xy: np.ndarray) -> np.ndarray:
    """The ground pattern at global points [..., 2] (m): value noise (smoothstep-interpolated lattice
    values) summed over :data:`TEXTURE_OCTAVES`, in [-1, 1]. A pure function of the position."""
    out = np.zeros(xy.shape[:-1])
    for k, (cell, weight) in enumerate(TEXTURE_OCTAVES):
        g = xy / cell
        i0 = np.floor(g).astype(np.int64)
        f = g - i0
        f = f * f * (3.0 - 2.0 * f)
        x0, y0 = i0[..., 0], i0[..., 1]
        v00, v10 = _lattice(x0, y0, k), _lattice(x0 + 1, y0, k)
        v01, v11 = _lattice(x0, y0 + 1, k), _lattice(x0 + 1, y0 + 1, k)
        top = v00 + f[..., 0] * (v10 - v00)
        bottom = v01 + f[..., 0] * (v11 - v01)
        out += weight * (top + f[..., 1] * (bottom - top))
    return out


def category_colour(category: str) -> np.ndarray:
    """RGB (0-255) of an agent category (nuScenes names)."""
    if category.startswith("human"):
        return np.array([240, 140, 30.0])
    if category in ("vehicle.bicycle", "vehicle.motorcycle"):
        return np.array([150, 60, 190.0])
    if category.startswith("vehicle.truck") or category.startswith("vehicle.bus") or category == "vehicle.trailer":
        return np.array([40, 80, 190.0])
    if category.startswith("vehicle"):
        return np.array([200, 35, 35.0])
    if category.startswith("movable_object"):
        return np.array([250, 110, 0.0])
    return np.array([150, 150, 150.0])


def _dashes(line: shapely.LineString) -> list[shapely.LineString]:
    length = line.length
    out = []
    start = 0.0
    while start < length:
        piece = shapely.ops.substring(line, start, min(start + DASH_ON_M, length))
        if piece.length > 0:
            out.append(piece)
        start += DASH_ON_M + DASH_OFF_M
    return out


@dataclass
class SceneGeometry:
    """Road geometry of one scene in global coordinates: drivable outlines and painted borders."""

    drivable_polygons: Sequence[np.ndarray]
    borders: Sequence[tuple[np.ndarray, str]] = ()
    drivable: Any = field(init=False, repr=False)
    _border_buffers: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        polys = [shapely.Polygon(np.asarray(p, dtype=np.float64)) for p in self.drivable_polygons
                 if len(p) >= 3]
        polys = [p if p.is_valid else shapely.make_valid(p) for p in polys]
        self.drivable = shapely.union_all(polys) if polys else shapely.Polygon()
        shapely.prepare(self.drivable)
        lines: dict[str, list] = {"white": [], "yellow": []}
        seen: set[bytes] = set()
        for points, kind in self.borders:
            if kind not in PAINTED_TYPES:
                continue
            pts = np.round(np.asarray(points, dtype=np.float64), 3)
            key = pts.tobytes()
            rev = pts[::-1].copy().tobytes()
            if key in seen or rev in seen:  # a border shared by two lanes is listed twice
                continue
            seen.add(key)
            line = shapely.LineString(pts)
            if kind == "dashed":
                lines["white"].extend(_dashes(line))
            elif kind == "double_solid":
                lines["yellow"].append(line)
            else:
                lines["white"].append(line)
        # one buffer of all painted lines per level (the border mask), and one of the yellow ones
        # (the colour, asked only of painted points)
        self._painted, self._yellow = [], []
        white, yellow = lines["white"], lines["yellow"]
        for level in BORDER_LEVELS_M:
            for parts, out in ((white + yellow, self._painted), (yellow, self._yellow)):
                if not parts:
                    out.append(None)
                    continue
                b = shapely.MultiLineString(parts).buffer(level, cap_style="flat")
                shapely.prepare(b)
                out.append(b)

    @classmethod
    def from_network(cls, network: Any) -> "SceneGeometry":
        borders = []
        for lane in network.lanes():
            borders.append((lane.left_border, lane.left_border_type))
            borders.append((lane.right_border, lane.right_border_type))
        return cls(list(network.drivable_polygons()), borders)

    def is_drivable(self, xy: np.ndarray) -> np.ndarray:
        """bool [...] for global points [..., 2]."""
        xy = np.asarray(xy, dtype=np.float64)
        return shapely.contains_xy(self.drivable, xy[..., 0], xy[..., 1])

    def border_colour(self, xy: np.ndarray, level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(white, yellow) bool [K] for points [K, 2] and buffer level indices [K]."""
        painted = np.zeros(len(xy), dtype=bool)
        yellow = np.zeros(len(xy), dtype=bool)
        for li in range(len(BORDER_LEVELS_M)):
            sel = np.flatnonzero(level == li)
            if len(sel) == 0 or self._painted[li] is None:
                continue
            painted[sel] = shapely.contains_xy(self._painted[li], xy[sel, 0], xy[sel, 1])
            if self._yellow[li] is not None:
                hit = sel[painted[sel]]
                yellow[hit] = shapely.contains_xy(self._yellow[li], xy[hit, 0], xy[hit, 1])
        return painted & ~yellow, yellow


@dataclass(frozen=True)
class AgentBox:
    """An annotated object: centre [3] (global, m), size ``wlh`` [3] (m), yaw (rad), category."""

    center: np.ndarray
    wlh: np.ndarray
    yaw: float
    category: str

    def corners(self) -> np.ndarray:
        """[8, 3] corners in the global frame."""
        w, l, h = (float(v) for v in self.wlh)
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        local = np.array([[sx * l / 2, sy * w / 2, sz * h / 2] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)])
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return local @ rot.T + np.asarray(self.center, dtype=np.float64)


@dataclass(frozen=True)
class RenderedFrame:
    rgb: np.ndarray      # [H, W, 3] uint8
    seg: np.ndarray      # [2, H, W] bool: drivable, lane_border
    objects: np.ndarray  # [H, W] bool


def global_to_ego(points: np.ndarray, ego_pose: Sequence[float]) -> np.ndarray:
    """Global points [..., 2 or 3] -> ego frame of pose ``(x, y, yaw)`` (z unchanged)."""
    x, y, yaw = (float(v) for v in ego_pose)
    p = np.array(points, dtype=np.float64, copy=True)
    dx, dy = p[..., 0] - x, p[..., 1] - y
    c, s = np.cos(yaw), np.sin(yaw)
    p[..., 0] = c * dx + s * dy
    p[..., 1] = -s * dx + c * dy
    return p


def ego_to_global(points: np.ndarray, ego_pose: Sequence[float]) -> np.ndarray:
    """Ego-frame points [..., 2] of pose ``(x, y, yaw)`` -> global [..., 2]."""
    x, y, yaw = (float(v) for v in ego_pose)
    p = np.asarray(points, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([x + c * p[..., 0] - s * p[..., 1], y + s * p[..., 0] + c * p[..., 1]], axis=-1)


class FrameRenderer:
    """Renders frames of one camera; the per-pixel ground rays are computed once."""

    def __init__(self, camera: PinholeCamera, max_range_m: float = 80.0, texture: bool = True):
        self.camera = camera
        self.max_range_m = float(max_range_m)
        self.texture = bool(texture)
        centres = camera.pixel_centres()
        ground = camera.backproject_ground(centres, max_range_m=max_range_m)
        self.ground_mask = ~np.isnan(ground[..., 0])                      # [H, W]
        self.ground_ego = ground[self.ground_mask]                         # [G, 2]
        # Ground footprint of a pixel: the smaller of its extents across (columns) and along (rows) the
        # view; near the horizon the row extent grows without bound, and lines would smear into blobs.
        feet = []
        for step in ([0.5, 0.0], [0.0, 0.5]):
            a = camera.backproject_ground(centres - step)[self.ground_mask]
            b = camera.backproject_ground(centres + step)[self.ground_mask]
            d = np.linalg.norm(a - b, axis=-1)
            feet.append(np.where(np.isnan(d), np.inf, d))
        foot = np.minimum(*feet)
        # the texture fades where a pixel's footprint (its larger extent) outgrows the finest cells
        self.texture_fade = np.clip(TEXTURE_OCTAVES[0][0] / np.maximum(*feet), 0.0, 1.0)
        need = np.maximum(BORDER_MIN_HALF_WIDTH_M, 0.5 * foot)
        self.border_level = np.minimum(np.searchsorted(BORDER_LEVELS_M, need - 1e-9), len(BORDER_LEVELS_M) - 1)
        dist = np.linalg.norm(self.ground_ego - camera.translation[:2], axis=-1)
        self.ground_fog = np.clip(dist / self.max_range_m, 0.0, 1.0) ** 1.5 * 0.7
        h = camera.height
        rows = np.arange(h)[:, None, None] + 0.5
        horizon = camera.horizon_row()
        t = np.clip(rows / max(horizon, 1.0), 0.0, 1.0)
        self.background = np.round(np.broadcast_to(SKY_TOP * (1 - t) + SKY_HORIZON * t,
                                                   (h, camera.width, 3))).astype(np.uint8)
        fog = self.ground_fog[None, :, None]
        #: colour of every ground pixel for each class (grass, road, white, yellow), fog applied: [4, G, 3]
        self.palette = np.round(GROUND_COLOURS[:, None, :] * (1 - fog) + HAZE * fog).astype(np.uint8)
        self.uv = centres

    def render(self, geometry: SceneGeometry, ego_pose: Sequence[float],
               agents: Iterable[AgentBox] = ()) -> RenderedFrame:
        cam = self.camera
        h, w = cam.height, cam.width
        xy = ego_to_global(self.ground_ego, ego_pose)
        drivable = geometry.is_drivable(xy)
        # painted lines lie on the road: test only drivable ground points (half the work)
        white = np.zeros(len(xy), dtype=bool)
        yellow = np.zeros(len(xy), dtype=bool)
        white[drivable], yellow[drivable] = geometry.border_colour(xy[drivable], self.border_level[drivable])
        seg = np.zeros((2, h, w), dtype=bool)
        seg[0][self.ground_mask] = drivable
        seg[1][self.ground_mask] = white | yellow

        cls = drivable.astype(np.int64) + white * 1 + yellow * 2  # 0 grass, 1 road, 2 white, 3 yellow
        rgb = self.background.copy()
        if self.texture:
            shade = 1.0 + TEXTURE_AMPLITUDE[cls] * self.texture_fade * ground_texture(xy)
            base = GROUND_COLOURS[cls] * shade[:, None]
            fog = self.ground_fog[:, None]
            rgb[self.ground_mask] = np.round(np.clip(base * (1 - fog) + HAZE * fog, 0, 255)).astype(np.uint8)
        else:
            rgb[self.ground_mask] = self.palette[cls, np.arange(len(cls))]

        objects = np.zeros((h, w), dtype=bool)
        boxes = []
        agents = list(agents)
        if agents:
            # cheap culling on the centres first: far away or well outside the field of view
            centres = global_to_ego(np.array([a.center[:2] for a in agents]), ego_pose)
            radius = np.array([0.5 * float(np.hypot(a.wlh[0], a.wlh[1])) for a in agents])
            ahead = centres[:, 0] - cam.translation[0]
            half_fov = abs(cam.width / 2.0 / cam.intrinsic[0, 0])
            keep = (ahead + radius > 0.3) & (ahead - radius < self.max_range_m) \
                & (np.abs(centres[:, 1]) - radius < np.maximum(ahead, 0.0) * half_fov * 1.2 + 2.0)
            agents = [a for a, k in zip(agents, keep) if k]
        for agent in agents:
            corners = global_to_ego(agent.corners(), ego_pose)
            uv, depth = cam.project_ego(corners)
            if (depth <= 0.3).any():
                continue  # beside or behind the camera: not in view
            boxes.append((float(depth.mean()), uv, category_colour(agent.category)))
        for depth, uv, col in sorted(boxes, key=lambda b: -b[0]):
            mask = self._fill_hull(uv)
            if mask is None:
                continue
            f = min(1.0, depth / self.max_range_m) ** 1.5 * 0.7
            rgb[mask] = np.round(col * (1 - f) + HAZE * f).astype(np.uint8)
            objects |= mask
        return RenderedFrame(rgb, seg, objects)

    def _fill_hull(self, uv: np.ndarray) -> np.ndarray | None:
        """Pixels whose centre lies in the convex hull of the projected corners [8, 2]."""
        cam = self.camera
        lo = np.floor(uv.min(axis=0)).astype(int)
        hi = np.ceil(uv.max(axis=0)).astype(int)
        c0, r0 = max(lo[0], 0), max(lo[1], 0)
        c1, r1 = min(hi[0], cam.width), min(hi[1], cam.height)
        if c0 >= c1 or r0 >= r1:
            return None
        hull = shapely.MultiPoint(uv).convex_hull
        if hull.geom_type != "Polygon":
            return None
        path = MplPath(np.asarray(hull.exterior.coords))
        sub = self.uv[r0:r1, c0:c1].reshape(-1, 2)
        inside = path.contains_points(sub).reshape(r1 - r0, c1 - c0)
        mask = np.zeros((cam.height, cam.width), dtype=bool)
        mask[r0:r1, c0:c1] = inside
        return mask

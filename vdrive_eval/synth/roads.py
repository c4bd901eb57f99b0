"""The synthetic road network: roads made of lanes with widths and borders, and junctions.

Objects (all coordinates in metres; in a written dataset they are global nuScenes coordinates):

- :class:`Lane`: one lane, ``centerline`` [M, 2] in its driving direction, ``width_m``, and its two
  borders ``left_border`` / ``right_border`` [M, 2] (left/right seen in the driving direction) with a
  border type each: ``double_solid`` (centre line between opposite directions), ``dashed`` (between
  lanes of one direction), ``solid`` (outer lane edge, next to the shoulder) or ``none`` (virtual lanes
  inside a junction).
- :class:`Road`: a reference line with ``n_forward`` lanes to its right (driving along it) and
  ``n_backward`` lanes to its left (driving against it), paved shoulders of ``shoulder_m`` on both
  sides, and ``drivable_area`` [P, 2], the closed outline of lanes plus shoulders. ``kind`` is
  ``straight``, ``curve`` or ``connector`` (a turn through a junction: one lane, no shoulder).
- :class:`Junction`: an intersection square ``polygon`` [4, 2], drivable, with no lane borders.
- :class:`RoadNetwork`: the roads and junctions of one scene, with :meth:`RoadNetwork.to_json` /
  :meth:`RoadNetwork.from_json` for the ``vdrive_world.json`` sidecar.

Layouts are built in a right-hand-traffic local frame (ego starts near the origin heading +x); the
world mirrors them for left-hand-traffic (Singapore) logs and places them in global coordinates with
:meth:`RoadNetwork.transformed`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from vdrive_eval.synth.geometry import Polyline, bezier, concatenate, straight, arc

Transform = Callable[[np.ndarray], np.ndarray]


def _r(a: np.ndarray, decimals: int = 3) -> list:
    return np.round(np.asarray(a, dtype=np.float64), decimals).tolist()


@dataclass(frozen=True)
class Lane:
    """One lane: centreline and borders [M, 2] in driving direction, width in metres."""

    id: str
    road_id: str
    centerline: np.ndarray
    width_m: float
    left_border: np.ndarray
    right_border: np.ndarray
    left_border_type: str
    right_border_type: str

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "road_id": self.road_id, "width_m": round(self.width_m, 3),
                "centerline": _r(self.centerline), "left_border": _r(self.left_border),
                "right_border": _r(self.right_border), "left_border_type": self.left_border_type,
                "right_border_type": self.right_border_type}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Lane":
        return cls(d["id"], d["road_id"], np.asarray(d["centerline"], float), float(d["width_m"]),
                   np.asarray(d["left_border"], float), np.asarray(d["right_border"], float),
                   d["left_border_type"], d["right_border_type"])


@dataclass(frozen=True)
class Road:
    """A road: lanes, shoulders and the drivable-area outline [P, 2] (closed, not repeated)."""

    id: str
    kind: str
    reference_line: np.ndarray
    lanes: tuple[Lane, ...]
    shoulder_m: float
    drivable_area: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "reference_line": _r(self.reference_line),
                "shoulder_m": round(self.shoulder_m, 3), "drivable_area": _r(self.drivable_area),
                "lanes": [lane.to_json() for lane in self.lanes]}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Road":
        return cls(d["id"], d["kind"], np.asarray(d["reference_line"], float),
                   tuple(Lane.from_json(x) for x in d["lanes"]), float(d["shoulder_m"]),
                   np.asarray(d["drivable_area"], float))


@dataclass(frozen=True)
class Junction:
    """An intersection area: ``polygon`` [P, 2], drivable."""

    id: str
    polygon: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "polygon": _r(self.polygon)}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Junction":
        return cls(d["id"], np.asarray(d["polygon"], float))


@dataclass(frozen=True)
class RoadNetwork:
    """The roads and junctions of one scene."""

    roads: tuple[Road, ...]
    junctions: tuple[Junction, ...] = ()
    _lanes: dict[str, Lane] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_lanes", {ln.id: ln for r in self.roads for ln in r.lanes})

    def lanes(self) -> list[Lane]:
        return list(self._lanes.values())

    def lane(self, lane_id: str) -> Lane:
        return self._lanes[lane_id]

    def drivable_polygons(self) -> list[np.ndarray]:
        """Outlines [P, 2] of every drivable region (roads and junctions)."""
        return [r.drivable_area for r in self.roads] + [j.polygon for j in self.junctions]

    def transformed(self, fn: Transform) -> "RoadNetwork":
        """The network with every point array [..., 2] mapped through ``fn``."""
        roads = []
        for r in self.roads:
            lanes = tuple(Lane(ln.id, ln.road_id, fn(ln.centerline), ln.width_m, fn(ln.left_border),
                               fn(ln.right_border), ln.left_border_type, ln.right_border_type)
                          for ln in r.lanes)
            roads.append(Road(r.id, r.kind, fn(r.reference_line), lanes, r.shoulder_m, fn(r.drivable_area)))
        return RoadNetwork(tuple(roads), tuple(Junction(j.id, fn(j.polygon)) for j in self.junctions))

    def mirrored(self) -> "RoadNetwork":
        """Mirror y -> -y (right-hand to left-hand traffic); lefts and rights swap."""
        def flip(a: np.ndarray) -> np.ndarray:
            return a * np.array([1.0, -1.0])
        roads = []
        for r in self.roads:
            lanes = tuple(Lane(ln.id, ln.road_id, flip(ln.centerline), ln.width_m, flip(ln.right_border),
                               flip(ln.left_border), ln.right_border_type, ln.left_border_type)
                          for ln in r.lanes)
            roads.append(Road(r.id, r.kind, flip(r.reference_line), lanes, r.shoulder_m,
                              flip(r.drivable_area)[::-1].copy()))
        return RoadNetwork(tuple(roads), tuple(Junction(j.id, flip(j.polygon)[::-1].copy())
                                               for j in self.junctions))

    def to_json(self) -> dict[str, Any]:
        return {"roads": [r.to_json() for r in self.roads], "junctions": [j.to_json() for j in self.junctions]}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "RoadNetwork":
        return cls(tuple(Road.from_json(r) for r in d["roads"]),
                   tuple(Junction.from_json(j) for j in d.get("junctions", [])))


def make_road(road_id: str, kind: str, ref: Polyline, n_forward: int, n_backward: int, lane_w: float,
              shoulder: float) -> Road:
    """Build a road whose forward lanes lie right of ``ref`` and backward lanes left of it.

    Lane ids: ``<road>:f<i>`` / ``<road>:b<i>``, ``i = 0`` next to the reference line.
    """
    lanes = []
    for i in range(n_forward):
        left_t = ("double_solid" if n_backward else "solid") if i == 0 else "dashed"
        right_t = "solid" if i == n_forward - 1 else "dashed"
        lanes.append(Lane(f"{road_id}:f{i}", road_id, ref.offset(-(i + 0.5) * lane_w).points, lane_w,
                          ref.offset(-i * lane_w).points, ref.offset(-(i + 1) * lane_w).points,
                          left_t, right_t))
    for i in range(n_backward):
        left_t = ("double_solid" if n_forward else "solid") if i == 0 else "dashed"
        right_t = "solid" if i == n_backward - 1 else "dashed"
        lanes.append(Lane(f"{road_id}:b{i}", road_id, ref.offset((i + 0.5) * lane_w).points[::-1].copy(),
                          lane_w, ref.offset(i * lane_w).points[::-1].copy(),
                          ref.offset((i + 1) * lane_w).points[::-1].copy(), left_t, right_t))
    right_edge = ref.offset(-(n_forward * lane_w + shoulder)).points
    left_edge = ref.offset(n_backward * lane_w + shoulder).points
    outline = np.concatenate([right_edge, left_edge[::-1]])
    return Road(road_id, kind, ref.points, tuple(lanes), shoulder, outline)


def make_connector(road_id: str, line: Polyline, lane_w: float) -> Road:
    """A one-lane virtual road through a junction (no shoulders, borders of type ``none``)."""
    lane = Lane(f"{road_id}:f0", road_id, line.points, lane_w, line.offset(lane_w / 2).points,
                line.offset(-lane_w / 2).points, "none", "none")
    outline = np.concatenate([line.offset(-lane_w / 2).points, line.offset(lane_w / 2).points[::-1]])
    return Road(road_id, "connector", line.points, (lane,), 0.0, outline)


@dataclass(frozen=True)
class Layout:
    """A scene's road layout in the local right-hand frame.

    ``paths``: lane id -> the polyline that traffic in that lane follows (through junctions).
    ``ego_route``: the polyline the ego is steered along; ``ego_lanes``: keys of ``paths`` the ego
    uses, kept free of background traffic. ``side_lines``: (road id, reference line, n_forward, n_backward, lane_w,
    shoulder) used to place parked cars, pedestrians and objects beside the carriageway.
    """

    network: RoadNetwork
    paths: dict[str, Polyline]
    ego_route: Polyline
    ego_lanes: frozenset[str]
    side_lines: tuple[tuple[str, Polyline, int, int, float, float], ...]
    junction_s: float | None = None


def _lane_line(road: Road, lane_id: str) -> Polyline:
    for ln in road.lanes:
        if ln.id == lane_id:
            return Polyline(ln.centerline)
    raise KeyError(lane_id)


def straight_layout(rng: np.random.Generator, length: float, lane_w: float, shoulder: float) -> Layout:
    """A straight 2+2-lane road along +x from x = -100; the ego route is its inner forward lane."""
    ref = straight((-100.0, 0.0), 0.0, length + 100.0).resampled(2.0)
    road = make_road("r0", "straight", ref, 2, 2, lane_w, shoulder)
    paths = {ln.id: Polyline(ln.centerline) for ln in road.lanes}
    return Layout(RoadNetwork((road,)), paths, paths["r0:f0"].resampled(0.5), frozenset({"r0:f0"}),
                  (("r0", ref, 2, 2, lane_w, shoulder),))


def curve_layout(rng: np.random.Generator, length: float, lane_w: float, shoulder: float) -> Layout:
    """A 2+2-lane road: straight, then an arc (radius 35-150 m, 35-90 deg, either way), then straight."""
    lead_in = float(rng.uniform(130.0, 190.0))
    radius = float(rng.uniform(35.0, 150.0))
    angle = float(np.deg2rad(rng.uniform(35.0, 90.0)) * rng.choice([-1.0, 1.0]))
    a = straight((-100.0, 0.0), 0.0, lead_in)
    b = arc(tuple(a.points[-1]), 0.0, radius, angle, step=1.0)
    c = straight(tuple(b.points[-1]), angle, max(60.0, length - lead_in - radius * abs(angle) + 60.0))
    ref = concatenate([a.resampled(2.0), b, c.resampled(2.0)])
    road = make_road("r0", "curve", ref, 2, 2, lane_w, shoulder)
    paths = {ln.id: Polyline(ln.centerline).resampled(1.0) for ln in road.lanes}
    return Layout(RoadNetwork((road,)), paths, paths["r0:f0"].resampled(0.5), frozenset({"r0:f0"}),
                  (("r0", ref, 2, 2, lane_w, shoulder),))


def intersection_layout(rng: np.random.Generator, x_junction: float, turn: str, lane_w: float,
                        shoulder: float) -> Layout:
    """A 2+2-lane main road along +x crossed at ``x_junction`` by a 2+2-lane road along +y.

    ``turn`` is ``left`` (from the inner forward lane into the cross road's +y lanes) or ``right``
    (from the outer forward lane into its -y lanes); the ego route is approach lane + connector + exit.
    """
    hw = 2 * lane_w + shoulder  # half width of a road, to the shoulder edge
    far = 260.0
    west = make_road("r0", "straight", straight((-100.0, 0.0), 0.0, x_junction - hw + 100.0).resampled(2.0),
                     2, 2, lane_w, shoulder)
    east = make_road("r1", "straight", straight((x_junction + hw, 0.0), 0.0, far).resampled(2.0),
                     2, 2, lane_w, shoulder)
    south = make_road("r2", "straight", straight((x_junction, -hw - far), np.pi / 2, far).resampled(2.0),
                      2, 2, lane_w, shoulder)
    north = make_road("r3", "straight", straight((x_junction, hw), np.pi / 2, far).resampled(2.0),
                      2, 2, lane_w, shoulder)
    junction = np.array([[x_junction - hw, -hw], [x_junction + hw, -hw], [x_junction + hw, hw],
                         [x_junction - hw, hw]])
    if turn == "left":
        approach, exit_road, exit_lane, exit_path = "r0:f0", north, "r3:f0", "r2:f0"
    else:
        approach, exit_road, exit_lane, exit_path = "r0:f1", south, "r2:b1", "r2:b1"
    a_line = _lane_line(west, approach)
    e_line = _lane_line(exit_road, exit_lane)
    p0, p1 = a_line.points[-1], e_line.points[0]
    h0 = 0.0
    h1 = np.pi / 2 if turn == "left" else -np.pi / 2
    conn_line = bezier(p0, h0, p1, h1, n=80)
    connector = make_connector("c0", conn_line, lane_w)
    network = RoadNetwork((west, east, south, north, connector), (Junction("j0", junction),))
    # Through traffic: join the lane pieces on either side of the junction into one straight path.
    paths: dict[str, Polyline] = {}
    for first, second in ((west, east), (south, north)):
        for i in range(2):
            fwd = concatenate([_lane_line(first, f"{first.id}:f{i}"), _lane_line(second, f"{second.id}:f{i}")])
            back = concatenate([_lane_line(second, f"{second.id}:b{i}"), _lane_line(first, f"{first.id}:b{i}")])
            paths[f"{first.id}:f{i}"] = fwd.resampled(1.0)
            paths[f"{first.id}:b{i}"] = back.resampled(1.0)
    route = concatenate([a_line, conn_line, e_line]).resampled(0.5)
    side = tuple((r.id, Polyline(r.reference_line), 2, 2, lane_w, shoulder) for r in (west, east, south, north))
    return Layout(network, paths, route, frozenset({approach, exit_path}), side,
                  junction_s=float(a_line.length))

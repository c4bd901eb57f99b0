"""Speed of ``vdrive`` v2's map-compliance rate on a val-sized synthetic set (6,019 samples, ~40 agents,
one drivable-area patch per sample), beside ``vdrive@1`` (no map rate) and a straightforward
per-sample shapely loop computing the same map rate.

Each sample's drivable area is a road along its ground-truth path (a 3.5 m half-width corridor, so
that noisy predictions leave it) crossed by a side street, with a traffic island (a hole) in every
fifth sample: a union of a few hundred vertices, as a nuScenes patch around one ego pose.

Reports medians of --repeat runs on this machine, the ratio ``vdrive`` / ``vdrive@1`` (the issue's
bar: within 2x) and the ratio loop / ours. Timings are noisy; read the ratios.

    python benchmarks/map_speed.py [--samples 6019] [--agents 40] [--repeat 3]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

sys.path.insert(0, str(Path(__file__).resolve().parent))
from openloop_speed import make_set, timed  # noqa: E402

from vdrive_eval.geometry.boxes import box_corners, ego_footprints  # noqa: E402
from vdrive_eval.geometry.heading import headings_from_displacement  # noqa: E402
from vdrive_eval.io.groundtruth import SampleMap, groundtruth_from_dict  # noqa: E402
from vdrive_eval.io.predictions import predictions_from_dict  # noqa: E402
from vdrive_eval.openloop.evaluate import step_values  # noqa: E402
from vdrive_eval.openloop.protocol import load_protocol  # noqa: E402


def add_maps(gt):
    maps = []
    for i in range(len(gt)):
        path = np.vstack([[-20.0, 0.0], [0.0, 0.0], gt.ego_future[i, :, :2]])
        if np.hypot(*(path[-1] - path[-2])) < 1e-6:
            path = np.vstack([path, path[-1] + [1.0, 0.0]])
        road = LineString(path).buffer(3.5, quad_segs=8)
        side = box(8.0, -40.0, 16.0, 40.0)
        area = shapely.union(road, side)
        if i % 5 == 0:
            area = shapely.difference(area, box(10.0, 6.0, 14.0, 30.0))
        polys = [area] if area.geom_type == "Polygon" else list(area.geoms)
        rings = tuple(tuple([np.asarray(p.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in p.interiors])
                      for p in polys)
        maps.append(SampleMap("synthetic", rings, (), (), ()))
    return replace(gt, maps=tuple(maps), version=2)


def shapely_loop(gt, preds) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: build its drivable polygon, then per step a footprint polygon and ``covers``."""
    index = {t: i for i, t in enumerate(preds.tokens)}
    off = np.zeros((len(gt), 6), dtype=bool)
    counted = np.zeros((len(gt), 6), dtype=bool)
    for i, tok in enumerate(gt.tokens):
        polys = [Polygon(r[0], list(r[1:])) for r in gt.maps[i].drivable_area]
        area = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
        traj = preds.trajectory[index[tok]][None]
        head = np.where(np.isnan(preds.heading[index[tok]][None]), headings_from_displacement(traj, 0.0, 0.2),
                        preds.heading[index[tok]][None])
        ego = ego_footprints(traj, head, gt.footprint_offset_m[i], gt.ego_length_m, gt.ego_width_m)[0]
        ego_gt = ego_footprints(gt.ego_future[i:i + 1, :, :2], gt.ego_future[i:i + 1, :, 2], gt.footprint_offset_m[i],
                                gt.ego_length_m, gt.ego_width_m)[0]
        for t in range(6):
            if not gt.ego_future_valid[i, t] or not area.covers(Polygon(box_corners(ego_gt[t]))):
                continue
            counted[i, t] = True
            off[i, t] = not area.covers(Polygon(box_corners(ego[t])))
    return off, counted


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=6019)
    ap.add_argument("--agents", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    gt_raw, pred_raw = make_set(args.samples, args.agents)
    gt = add_maps(groundtruth_from_dict(gt_raw, "synthetic"))
    preds = predictions_from_dict(pred_raw)
    nv = np.mean([sum(len(r) for r in p) for m in gt.maps for p in m.drivable_area])
    print(f"{args.samples} samples x {args.agents} agents, drivable area of {nv:.0f} vertices per sample")
    v1 = load_protocol("vdrive@1")
    v2 = load_protocol("vdrive")
    t1, _ = timed(lambda: step_values(preds, gt, v1), args.repeat)
    t2, sv = timed(lambda: step_values(preds, gt, v2), args.repeat)
    print(f"metrics vdrive@1 (no map rate): {t1:.3f} s; vdrive@2 (with the map rate): {t2:.3f} s "
          f"(median of {args.repeat}); ratio {t2 / t1:.2f}x (bar: 2x)")
    t_loop, (off, counted) = timed(lambda: shapely_loop(gt, preds), 1)
    same_counted = (counted == sv.intersection_counted).mean()
    agree = (off[counted] == sv.intersection[counted]).mean()
    rate = 100.0 * off[counted].mean()
    print(f"per-sample shapely loop: {t_loop:.2f} s; counted steps agree {same_counted * 100:.3f} %, "
          f"off-map decisions agree {agree * 100:.3f} % (off-map rate {rate:.1f} %)")
    print(f"ratio loop / vdrive@2 map part: {t_loop / max(t2 - t1, 1e-9):.1f}x; loop / whole vdrive@2: {t_loop / t2:.1f}x")


if __name__ == "__main__":
    from vdrive_eval.errors import run_main

    raise SystemExit(run_main(main))

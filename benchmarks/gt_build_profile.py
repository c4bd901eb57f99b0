"""Where the CPU time of ``gt build`` goes, measured inside one whole build (issue 29's 60 s target).

Builds the ground truth of a synthetic dataroot (850 scenes of 39-41 keyframes, nuScenes trainval's size,
``vdrive-eval synth`` into a temporary folder unless --dataroot names one) exactly as ``gt build --split
all --out gt.json`` does (``write_groundtruth_file``, one process), with a CPU timer (``time.process_time``)
around the table reading, the map layers of each sample, the GEOS set operations within them
(``shapely.union_all``, ``shapely.intersection``), the agents and the JSON line of each sample. The
table goes to --out (default benchmarks/results/gt_build_profile.md).

The table reading and the GEOS set operations are work that any build giving the same bytes must do
(the unions on the 1e-6 m grid and the patch cuts are what the bytes are); their sum is the lower bound
the table reports.

    python benchmarks/gt_build_profile.py [--scenes 850] [--dataroot DIR] [--out FILE]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 60.0  # issue 29: gt build at trainval size


def synth(out: Path, scenes: int) -> Path:
    subprocess.run([sys.executable, "-m", "vdrive_eval", "synth", "--out", str(out), "--scenes", str(scenes),
                    "--seed", "0", "--val-fraction", str(min(0.3, 150 / scenes)), "--scene-length", "39", "41"],
                   check=True, stdout=subprocess.DEVNULL, cwd=REPO)
    return out


def profile(root: Path, out_json: Path) -> tuple[Counter, int, float]:
    """(CPU seconds per part, samples written, CPU seconds of the whole build) of one build of ``root``."""
    import shapely

    from vdrive_eval.io import nuscenes, nuscenes_map, nuscenes_stream

    spent: Counter = Counter()
    inside = [0]  # > 0 while a sample's map layers are being built

    def timed(owner, name: str, part: str, geos: bool = False) -> None:
        f = getattr(owner, name)

        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            if geos and not inside[0]:  # counted only within the map layers
                return f(*args, **kwargs)
            inside[0] += part == "map"
            t = time.process_time()
            try:
                return f(*args, **kwargs)
            finally:
                spent[part] += time.process_time() - t
                inside[0] -= part == "map"

        setattr(owner, name, wrapper)

    timed(nuscenes, "_prepare", "tables")
    timed(nuscenes_map, "sample_map", "map")
    timed(shapely, "union_all", "geos", geos=True)
    timed(shapely, "intersection", "geos", geos=True)
    timed(nuscenes, "_agents", "agents")
    timed(nuscenes_stream, "sample_line", "lines")
    t = time.process_time()
    counts = nuscenes.write_groundtruth_file(root, "v1.0-trainval", out_json, split="all", decimals=6)
    return spent, counts.samples, time.process_time() - t


def table(spent: Counter, samples: int, total: float, scenes: int, locations: int) -> str:
    floor = spent["tables"] + spent["geos"]
    rows = [
        ("reading and checking the tables (`_prepare`)", spent["tables"]),
        ("GEOS set operations of the map layers (`shapely.union_all`, `shapely.intersection`)", spent["geos"]),
        ("the rest of the map layers (`nuscenes_map.sample_map` less the above)", spent["map"] - spent["geos"]),
        ("agents (`nuscenes._agents`)", spent["agents"]),
        ("JSON lines (`nuscenes_stream.sample_line`)", spent["lines"]),
        ("everything else (poses, ego status, moving and rounding, writing)",
         total - spent["tables"] - spent["map"] - spent["agents"] - spent["lines"]),
        ("the whole build", total),
    ]
    out = [f"{samples:,} samples ({scenes} synthetic scenes over {locations} map location{'s' * (locations != 1)}), one "
           f"`gt build --split all --out gt.json` (JSON, one process) timed from inside with `time.process_time` on "
           f"{os.cpu_count()} CPU cores shared with other work. `python benchmarks/gt_build_profile.py`, which writes "
           f"this table.", "",
           "| part | CPU | per sample | share |", "| --- | --- | --- | --- |"]
    out += [f"| {label} | {s:.1f} s | {1e3 * s / samples:.2f} ms | {100 * s / total:.0f} % |" for label, s in rows]
    out += ["", f"Work any build with these bytes must do (the tables and the GEOS set operations): {floor:.1f} s "
            f"of CPU. Issue 29's target is {TARGET_S:.0f} s for the whole build at trainval size (850 scenes)."]
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataroot", type=Path, default=None, help="An existing synthetic dataroot to use.")
    ap.add_argument("--scenes", type=int, default=850)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "gt_build_profile.md")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataroot or synth(Path(tmp) / "data", args.scenes)
        spent, samples, total = profile(root, Path(tmp) / "gt.json")
        scenes = len(json.loads((root / "v1.0-trainval" / "scene.json").read_text()))
        locations = len({rec["location"] for rec in json.loads((root / "v1.0-trainval" / "log.json").read_text())})
    text = table(spent, samples, total, scenes, locations)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())

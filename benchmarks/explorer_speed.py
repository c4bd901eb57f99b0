"""Explorer size and responsiveness on a val-sized synthetic set (6,019 samples, ~40 agents, 6 steps, 3 methods).

Builds the set with ``openloop_speed.make_set`` (commands set from the last ground-truth point, so the
by-command summary and filter have work; each sample gets a map patch of the embedded ground truth, cycled,
so that the map layers are exported and drawn), writes the explorer with ``vdrive-eval explore``, opens it
from ``file://`` in headless Chromium (Debian's chromium + chromedriver, driven by selenium) and reads
``performance.now()`` inside the page:

* time to first render: from navigation start to the second animation frame after the page drew the
  table and the first sample (data.js parsed, arrays decoded, summary, table, diff and BEV built);
* time to switch samples: ``explorer.select(i)`` (title, BEV canvas, detail table, table rows) up to
  the next animation frame, over ``--switches`` random samples;
* a filter change (``|mean L2 A - B| > x``) over all samples, and one keyboard "next" (j).

Medians (and the 95th percentile for switches) over ``--loads`` page loads. Timings are noisy on a
shared machine; each run prints the machine's numbers and writes them to ``--out`` (Markdown).

    python benchmarks/explorer_speed.py [--samples 6019] [--agents 40] [--loads 3] [--out benchmarks/explorer_speed.md]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from openloop_speed import make_set  # noqa: E402

SWITCH_JS = """
const done = arguments[arguments.length - 1];
const idx = arguments[0];
const out = [];
let k = 0;
function step() {
  if (k >= idx.length) { done(out); return; }
  const t = performance.now();
  window.explorer.select(idx[k]);
  const sync = performance.now() - t;
  requestAnimationFrame(() => { out.push([performance.now() - t, sync]); k++; setTimeout(step, 0); });
}
step();
"""

FILTER_JS = """
const done = arguments[arguments.length - 1];
const f = document.getElementById('f-l2diff');
const t = performance.now();
f.value = '0.5';
f.dispatchEvent(new Event('input'));
const n = Number(document.getElementById('row-count').textContent);
requestAnimationFrame(() => { const dt = performance.now() - t; f.value = ''; f.dispatchEvent(new Event('input')); done([dt, n]); });
"""

KEY_JS = """
const done = arguments[arguments.length - 1];
const t = performance.now();
document.dispatchEvent(new KeyboardEvent('keydown', {key: 'j'}));
requestAnimationFrame(() => done(performance.now() - t));
"""


def build(folder: Path, n: int, agents: int) -> tuple[Path, list[Path]]:
    gt, preds = make_set(n, agents)
    rng = np.random.default_rng(1)
    # map layers as real runs have them: the embedded ground truth's per-sample map patches, cycled
    from vdrive_eval.io.groundtruth import default_groundtruth_path  # noqa: PLC0415

    default = json.loads(default_groundtruth_path().read_text())
    maps = [s["map"] for s in default["samples"] if s.get("map")]
    if maps:
        gt["version"] = default["version"]
        for k, s in enumerate(gt["samples"]):
            s["map"] = maps[k % len(maps)]
    for s in gt["samples"]:
        y = s["ego_future"][-1][1]
        s["command"] = "left" if y > 2.0 else ("right" if y < -2.0 else "straight")
    gp = folder / "gt.json"
    gp.write_text(json.dumps(gt))
    paths = []
    for k, sigma in enumerate((0.3, 0.6, 1.2)):
        p = {tok: (np.asarray(s["ego_future"])[:, :2] + rng.normal(0, sigma, (6, 2))).round(4).tolist()
             for tok, s in ((s["token"], s) for s in gt["samples"])}
        path = folder / f"noisy_{k}.json"
        path.write_text(json.dumps({"format": "vdrive-eval/predictions", "version": 1, "method": f"noise {sigma} m",
                                    "frame": "ego", "predictions": p}))
        paths.append(path)
    return gp, paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=6019)
    ap.add_argument("--agents", type=int, default=40)
    ap.add_argument("--loads", type=int, default=3)
    ap.add_argument("--switches", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None, help="Write the results as Markdown here.")
    args = ap.parse_args()

    from selenium import webdriver  # noqa: PLC0415
    from selenium.webdriver.chrome.service import Service  # noqa: PLC0415

    load_before = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="explorer_speed_"))
    try:
        gp, preds = build(tmp, args.samples, args.agents)
        site = tmp / "site"
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "from vdrive_eval.cli import main; main()", "explore", *map(str, preds), "--gt", str(gp),
                        "--out", str(site)], check=True)
        export_s = time.perf_counter() - t
        sizes = {p.name: p.stat().st_size for p in sorted(site.iterdir())}
        opts = webdriver.ChromeOptions()
        opts.binary_location = shutil.which("chromium")
        for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1700,1000"):
            opts.add_argument(a)
        opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        drv = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)
        drv.set_script_timeout(120)
        version = drv.capabilities.get("browserVersion")
        firsts, decodes, switches, syncs, filters, keys = [], [], [], [], [], []
        rng = np.random.default_rng(0)
        try:
            for _ in range(args.loads):
                drv.get((site / "index.html").as_uri())
                for _ in range(200):
                    tm = drv.execute_script("return window.explorer && window.explorer.timings")
                    if tm and tm.get("first_render_ms"):
                        break
                    time.sleep(0.05)
                errors = [e for e in drv.get_log("browser") if e["level"] == "SEVERE"]
                if errors:
                    raise SystemExit(f"console errors: {errors}")
                firsts.append(tm["first_render_ms"])
                decodes.append(tm["decoded_ms"] - tm["script_start_ms"])
                drv.execute_script("window.explorer.showTab('samples')")
                idx = [int(i) for i in rng.integers(0, args.samples, args.switches)]
                got = drv.execute_async_script(SWITCH_JS, idx)
                switches += [g[0] for g in got]
                syncs += [g[1] for g in got]
                dt, n_rows = drv.execute_async_script(FILTER_JS)
                filters.append(dt)
                keys.append(drv.execute_async_script(KEY_JS))
        finally:
            drv.quit()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    med = statistics.median
    p95 = float(np.percentile(switches, 95))
    lines = [
        f"# Explorer speed ({args.samples} samples, {args.agents} agents per sample, 3 methods)",
        "",
        f"Measured with `python benchmarks/explorer_speed.py --samples {args.samples} --agents {args.agents} "
        f"--loads {args.loads} --switches {args.switches}` in headless Chromium {version} (file://, selenium), "
        "`performance.now()` inside the page; medians over the page loads. "
        f"Machine: {os.cpu_count()} CPUs, load average {load_before:.1f} before and {os.getloadavg()[0]:.1f} after the run "
        "(other jobs share it: read the numbers as upper bounds).",
        "",
        "| what | value |",
        "| --- | --- |",
        f"| `vdrive-eval explore` (3 methods, 3 pairwise comparisons with 1000 bootstrap + 1000 permutations) | {export_s:.1f} s |",
        *[f"| {name} | {size / 2**20:.2f} MiB |" for name, size in sizes.items()],
        f"| time to first render (navigation start to the drawn table and sample) | {med(firsts):.0f} ms |",
        f"| of which decoding the base64 arrays | {med(decodes):.0f} ms |",
        f"| switch samples (select + next frame), median / 95th percentile of {len(switches)} | "
        f"{med(switches):.1f} / {p95:.1f} ms |",
        f"| of which the page's own work (title, canvas, detail, rows), median | {med(syncs):.1f} ms |",
        f"| filter `|mean L2 A - B| > 0.5` over all samples ({n_rows} rows pass) + next frame | {med(filters):.1f} ms |",
        f"| keyboard next (j) + next frame | {med(keys):.1f} ms |",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    from vdrive_eval.errors import run_main

    raise SystemExit(run_main(main))

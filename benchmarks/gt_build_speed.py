"""CPU, wall time and peak memory of ``gt build`` at trainval size, against an earlier commit's code.

``speed`` (the default): a synthetic nuScenes dataroot of --scenes scenes of 39-41 keyframes (850:
~34,000 samples, nuScenes trainval's size; ``vdrive-eval synth`` into a temporary folder unless
--dataroot names one) is turned into a ground truth (``gt build --split all``, JSON) by the code of
--baseline (a commit, extracted with ``git archive`` and run with it first on ``PYTHONPATH``) with each
--baseline-jobs value and by this checkout's code with each ``--jobs`` value, in turn, alternating, --repeat
times each. Every figure is the median of whole-process runs from GNU ``/usr/bin/time`` (CPU: user +
system of all the processes); every output's sha256 must be the baseline's. The table goes to --out
(default benchmarks/results/gt_build_speed.md).

``paired``: the baseline and this code (``gt build``, one process each) run at the same time, each pinned
to its own CPU core, the cores swapped at each of --repeat pairs (default 2): on a shared machine whose
speed drifts by a factor of two over minutes, and whose two cores need not be equally fast, each pair's
CPU ratio is measured under the same conditions. The table goes to --out (default
benchmarks/results/gt_build_paired.md).

``check``: the same comparison of bytes only, on small datasets (two synthetic dataroots over the
four locations, tests/data/map-reference/dataroot), both frames, JSON (byte for byte) and ``.npz``
(what it holds: the baseline writes layout 1), this checkout's code with ``--jobs 1`` and ``2``;
exits 1 on any difference.

    python benchmarks/gt_build_speed.py [--scenes 850] [--repeat 1] [--jobs 1 2] [--baseline REV] [--baseline-jobs 1]
                                        [--candidate REV]
    python benchmarks/gt_build_speed.py paired [--scenes 850] [--repeat 2] [--baseline REV] [--candidate REV]
    python benchmarks/gt_build_speed.py check [--baseline REV]
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: main just before the vectorised map patches (issue 29) were merged: the bytes every later build must give
DEFAULT_BASELINE = "f582bfa"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def extract(rev: str, dest: Path) -> Path:
    """``vdrive_eval`` of commit ``rev`` under ``dest`` (what goes first on PYTHONPATH)."""
    blob = subprocess.run(["git", "-C", str(REPO), "archive", rev, "vdrive_eval"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(dest, filter="data")
    return dest


def build_cmd(args: list[str]) -> list[str]:
    # -P: the working folder does not go first on sys.path (run from the repository root it would put this
    # checkout's vdrive_eval before the baseline's on PYTHONPATH, and every run would time this code)
    return [sys.executable, "-P", "-c", "import sys; from vdrive_eval.cli import main; sys.exit(main())", "gt",
            "build", *args]


def env_for(code: Path) -> dict[str, str]:
    """The environment that runs ``code``'s vdrive_eval (checked: :func:`imported_from`)."""
    env = dict(os.environ, PYTHONPATH=str(code))
    found = imported_from(env)
    if found != (code / "vdrive_eval").resolve():
        raise SystemExit(f"PYTHONPATH={code} imports vdrive_eval from {found}, not from {code}")
    return env


def imported_from(env: dict[str, str]) -> Path:
    """The vdrive_eval package folder a :func:`build_cmd` run with ``env`` imports."""
    done = subprocess.run([*build_cmd([])[:2], "-c", "import vdrive_eval; print(vdrive_eval.__file__)"],
                          check=True, capture_output=True, text=True, env=env)
    return Path(done.stdout.strip()).resolve().parent


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, float, float]:
    """(CPU s, wall s, peak MiB) of one run of ``cmd``."""
    return run_together([(cmd, env, None)])[0]


def run_together(jobs: list[tuple[list[str], dict[str, str], int | None]]) -> list[tuple[float, float, float]]:
    """(CPU s, wall s, peak MiB) of each ``(cmd, env, core)``, all started at once (each pinned to ``core``
    unless it is None)."""
    with tempfile.TemporaryDirectory() as tmp:
        procs = []
        for i, (cmd, env, core) in enumerate(jobs):
            pin = None if core is None else (lambda c=core: os.sched_setaffinity(0, {c}))
            procs.append(subprocess.Popen(["/usr/bin/time", "-f", "%e %U %S %M", "-o", f"{tmp}/{i}.time", *cmd],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
                                          preexec_fn=pin))
        out = []
        for i, ((cmd, _, _), proc) in enumerate(zip(jobs, procs)):
            err = proc.communicate()[1]
            if proc.returncode != 0:
                raise SystemExit(f"{' '.join(cmd)} exited with {proc.returncode}: {err[-800:]}")
            wall, user, sys_, kib = Path(f"{tmp}/{i}.time").read_text().split()[-4:]
            out.append((float(user) + float(sys_), float(wall), int(kib) / 1024.0))
    return out


def synth(out: Path, scenes: int, seed: int, lengths: tuple[int, int], val_fraction: float) -> Path:
    subprocess.run(build_cmd([])[:4] + ["synth", "--out", str(out), "--scenes", str(scenes), "--seed", str(seed),
                                        "--val-fraction", str(val_fraction), "--scene-length", str(lengths[0]),
                                        str(lengths[1])],
                   check=True, stdout=subprocess.DEVNULL, env=env_for(REPO))
    return out


def load_avg() -> str:
    try:
        return " / ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def same_content(a: Path, b: Path) -> bool:
    """Whether two compact ground truths hold the same arrays (dtype, shape, values) and records (each
    map's text included, so the maps parsed from them are equal)."""
    import dataclasses

    import numpy as np

    from vdrive_eval.io.groundtruth import load_groundtruth_npz

    ga, gb = load_groundtruth_npz(a), load_groundtruth_npz(b)
    for f in dataclasses.fields(ga):
        if f.name in ("source", "maps"):
            continue
        x, y = getattr(ga, f.name), getattr(gb, f.name)
        if isinstance(x, np.ndarray):
            if not (isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape
                    and (x.tolist() == y.tolist() if x.dtype == object else x.tobytes() == y.tobytes())):
                return False
        elif x != y:
            return False
    return True


def check(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old, new = env_for(extract(args.baseline, tmp / "old")), env_for(REPO)
        roots = [synth(tmp / "s1", 10, 0, (25, 41), 0.25), synth(tmp / "s2", 16, 3, (20, 41), 0.5),
                 REPO / "tests" / "data" / "map-reference" / "dataroot"]
        bad = 0
        for root in roots:
            for frame in ("ego", "lidar_top"):
                for suffix, extra in ((".json", []), (".json", ["--decimals", "3", "--scene-descriptions"]),
                                      (".npz", [])):
                    if suffix == ".npz" and frame != "ego":
                        continue
                    cmd = ["--dataroot", str(root), "--split", "all", "--frame", frame, *extra, "--out"]
                    a = tmp / f"old{suffix}"
                    run(build_cmd(cmd + [str(a)]), old)
                    for jobs in ("1", "2"):
                        b = tmp / f"new{jobs}{suffix}"
                        run(build_cmd(cmd + [str(b), "--jobs", jobs]), new)
                        if suffix == ".npz":
                            # the baseline wrote layout 1, this code layout 2 (maps apart, strings coded): what
                            # they hold is compared, read back by this code's reader (which reads both)
                            same = same_content(a, b)
                            ha, hb = ("contents equal", "") if same else ("contents differ", "")
                        else:
                            ha, hb = sha256(a), sha256(b)
                            same = ha == hb
                        bad += not same
                        label = f"{root.name} {frame} {' '.join(extra)} {suffix} --jobs {jobs}"
                        print(f"{'same' if same else 'DIFFERENT':9} {label}  {ha[:16]} {hb[:16]}")
        print(f"{bad} differences against {args.baseline}")
        return 1 if bad else 0


def timed_builds(args: argparse.Namespace, tmp: Path) -> tuple[dict[str, str], dict[str, str], list[str], int]:
    """What ``speed`` and ``paired`` time: (the baseline's environment, the candidate's, the ``gt build``
    arguments up to ``--out``, the dataroot's scene count); the dataroot is synthesised under ``tmp``
    unless --dataroot names one."""
    old = env_for(extract(args.baseline, tmp / "old"))
    new = env_for(extract(args.candidate, tmp / "new") if args.candidate else REPO)
    root = args.dataroot or synth(tmp / "data", args.scenes, 0, (39, 41), min(0.3, 150 / args.scenes))
    n_scenes = len(json.loads((root / "v1.0-trainval" / "scene.json").read_text()))
    return old, new, ["--dataroot", str(root), "--split", "all", "--out"], n_scenes


def speed(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old, new, cmd, n_scenes = timed_builds(args, tmp)
        loads = [load_avg()]
        kinds = [(f"old{j}", old, j) for j in args.baseline_jobs] + [(f"new{j}", new, j) for j in args.jobs]
        runs: dict[str, list] = {k: [] for k, _, _ in kinds}
        digests: set[str] = set()
        for _ in range(args.repeat):
            for name, code, jobs in kinds:
                out = tmp / f"{name}.json"
                # the baseline's own default when timed with one process (an old commit may lack --jobs)
                extra = [] if name == "old1" else ["--jobs", str(jobs)]
                runs[name].append(run(build_cmd(cmd + [str(out)] + extra), code))
                digests.add(sha256(out))
                loads.append(load_avg())
        lines = (tmp / f"new{args.jobs[0]}.json").read_text().count("\n") - 1
    med = {k: tuple(statistics.median(r[j] for r in v) for j in range(3)) for k, v in runs.items()}
    same = len(digests) == 1
    after = f"at {args.candidate}" if args.candidate else "(this checkout)"
    rows = [(f"`gt build{'' if j == 1 else f' --jobs {j}'}` at {args.baseline} (before)", med[f"old{j}"])
            for j in args.baseline_jobs]
    rows += [(f"`gt build --jobs {j}` {after}", med[f"new{j}"]) for j in args.jobs]
    base = med["old1"] if "old1" in med else med[f"old{args.baseline_jobs[0]}"]
    out = [f"{lines:,} samples ({n_scenes} synthetic scenes of 39-41 keyframes over the four locations, `gt build "
           f"--split all --out gt.json`, JSON); median of {args.repeat} runs each, alternating, on {os.cpu_count()} "
           f"CPU cores shared with other work (1-minute / 5-minute / 15-minute load averages before and after each "
           f"run: {'; '.join(loads)}). CPU is user + system time of all the processes. "
           f"`python benchmarks/gt_build_speed.py`, which writes this table.", "",
           "| code | CPU | wall | peak memory (largest process) |", "| --- | --- | --- | --- |"]
    out += [f"| {label} | {c:.1f} s | {w:.1f} s | {m:.0f} MiB |" for label, (c, w, m) in rows]
    out += ["", "Ratios to the baseline's first row: " + "; ".join(
        f"{label.split('`')[1]} {label.rsplit('`', 1)[1].strip()}: CPU {c / base[0]:.3f}, wall {w / base[1]:.3f}"
        for label, (c, w, _) in rows[1:]) + f". The same bytes: {'yes' if same else 'NO'} "
        f"(sha256 {sorted(digests)[0][:16]}...)."]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(out) + "\n")
    print("\n".join(out))
    return 0 if same else 1


def paired(args: argparse.Namespace) -> int:
    if len(os.sched_getaffinity(0)) < 2:
        raise SystemExit("paired needs two CPU cores")
    core_a, core_b = sorted(os.sched_getaffinity(0))[:2]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old, new, cmd, n_scenes = timed_builds(args, tmp)
        pairs, digests, loads = [], set(), [load_avg()]
        for i in range(args.repeat):
            cores = (core_a, core_b) if i % 2 == 0 else (core_b, core_a)
            a, b = tmp / "old.json", tmp / "new.json"
            pairs.append((cores, *run_together([(build_cmd(cmd + [str(a)]), old, cores[0]),
                                                (build_cmd(cmd + [str(b)]), new, cores[1])])))
            digests |= {sha256(a), sha256(b)}
            loads.append(load_avg())
        lines = (tmp / "new.json").read_text().count("\n") - 1
    same = len(digests) == 1
    after = f"at {args.candidate}" if args.candidate else "(this checkout)"
    out = [f"{lines:,} samples ({n_scenes} synthetic scenes of 39-41 keyframes, `gt build --split all --out gt.json`, "
           f"JSON, one process): the baseline and this code run at the same time, each pinned to its own core of "
           f"{os.cpu_count()}, the cores swapped from one pair to the next (load averages before and after each pair: "
           f"{'; '.join(loads)}). CPU is user + system time. `python benchmarks/gt_build_speed.py paired`, which "
           f"writes this table.", "",
           "| pair | cores (before, after) | CPU before | CPU after | CPU after / before | wall before | wall after |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    ratios = []
    for i, (cores, (ca, wa, _), (cb, wb, _)) in enumerate(pairs, 1):
        ratios.append(cb / ca)
        out.append(f"| {i} | {cores[0]}, {cores[1]} | {ca:.1f} s | {cb:.1f} s | {cb / ca:.3f} | {wa:.1f} s | {wb:.1f} s |")
    out += ["", f"Before: `gt build` at {args.baseline}; after: `gt build --jobs 1` {after}. Median CPU ratio over the "
            f"{len(pairs)} pairs: {statistics.median(ratios):.3f}. The same bytes: {'yes' if same else 'NO'} "
            f"(sha256 {sorted(digests)[0][:16]}...)."]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(out) + "\n")
    print("\n".join(out))
    return 0 if same else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", nargs="?", choices=("speed", "paired", "check"), default="speed")
    ap.add_argument("--baseline", default=DEFAULT_BASELINE, help="The commit whose code gives the reference bytes.")
    ap.add_argument("--candidate", default=None,
                    help="A commit whose code to time instead of this checkout's (extracted as --baseline is).")
    ap.add_argument("--dataroot", type=Path, default=None, help="An existing synthetic dataroot to use.")
    ap.add_argument("--scenes", type=int, default=850)
    ap.add_argument("--repeat", type=int, default=None, help="Runs of each (speed: 1) or pairs (paired: 2).")
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2], help="The --jobs values to time this code with.")
    ap.add_argument("--baseline-jobs", type=int, nargs="+", default=[1],
                    help="The --jobs values to time the baseline with (1: its default, no --jobs option given).")
    ap.add_argument("--out", type=Path, default=None,
                    help="The table (default benchmarks/results/gt_build_speed.md, for paired gt_build_paired.md).")
    args = ap.parse_args()
    if shutil.which("/usr/bin/time") is None:
        raise SystemExit("needs GNU /usr/bin/time")
    if args.repeat is None:
        args.repeat = 2 if args.mode == "paired" else 1
    if args.out is None:
        args.out = REPO / "benchmarks" / "results" / ("gt_build_paired.md" if args.mode == "paired" else "gt_build_speed.md")
    return {"check": check, "paired": paired, "speed": speed}[args.mode](args)


if __name__ == "__main__":
    raise SystemExit(main())

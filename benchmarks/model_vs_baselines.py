"""VDRive beside the constant-velocity and ego-status MLP baselines, and the paper's ablations.

On the val split of a synthetic camera world (default: the default synthetic dataset,
``vdrive-eval synth --scenes 32 --seed 0 --camera``) under the default protocol (``vdrive``), this
trains the VDRive pipeline with CONFIG and one variant per ablation, each reusing the stages of the
main run whose config is unchanged (``train --reuse-from``), and reports L2 at 1/2/3 s and collision
for every row. Rows:

* baselines: constant velocity, ego-status MLP (trained on the train split's ground truth);
* reference: an image-free MLP on VDRive's own non-image inputs (its ego-status token, previous
  action and command; :func:`inputs_mlp`), i.e. what the model could reach without the camera;
* VDRive with CONFIG;
* ablations: refinement head Transformer / LSTM / GRU / none; without the risky counterfactual scenes;
  without preference fine-tuning; critic weight ``omega_Q = 0``; the VLA with / without the
  ego-status token (the paper's VLA sees only the image, the previous action and command); the paper's
  refinement head; and the scene tokenizer's codebook halved and doubled (every stage retrains).

Usage::

    python benchmarks/model_vs_baselines.py --work /tmp/vdrive-bench [--data DIR] [--config small]
        [--seeds 0 1 2] [--variant-seeds 1] [--seeded-axes "VLA inputs"] [--extra-configs small_temporal]
        [--device auto] [--variants all|main] [--out reports/model/model_vs_baselines.md]
        [--test-data DIR [--test-split val]]

Seeds: every seed of ``--seeds`` trains the main config (its ``seed`` key overridden), the
ego-status MLP (its seed), the ``--extra-configs`` configs (the first ``--extra-seeds`` seeds; each
reuses the main run's stages of that seed whose config sections are unchanged, so ``--config small_nav
--extra-configs small`` trains one more refinement head per seed) and the variants of the
``--seeded-axes`` axes; the first ``--variant-seeds`` seeds train every variant. The table gives
mean +- sd over the seeds a row has (sample sd, n - 1; "-" with one seed), a second table every
seed's numbers.

Test world: ``--test-data`` names a second camera world of other scenes (another synth seed, e.g.
``vdrive-eval synth --scenes 128 --seed 1 --val-fraction 1 --camera``, every scene in val). Every
row's models also predict its ``--test-split`` and are scored there, paired with the ego-status MLP as
on val: a third split, since the head settings were chosen on val. A world of the training world's
seed, or one sharing a sample token with its train split, is refused.

Writes ``OUT`` (markdown) and ``OUT`` with ``.json`` (every summary), and prints the table; the val
predictions of every VDRive row of the first seed go to ``--predictions-dir`` with an ablation spec
``reports/model_ablation.toml`` (one axis per ablation, the main run proposed), so that
``vdrive-eval ablation reports/model_ablation.toml`` adds bootstrap intervals and paired tests.
Training time on CPU: about one ``small`` run for the main row plus the changed stages of each
variant; runs in ``--work`` are resumed, so a second call only predicts and scores (the training
time of a run is kept in its folder, ``bench_train_s.json``, and reported from there).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def variants(main_cfg: dict) -> list[tuple[str, str, str, dict]]:
    """(axis, main label on that axis, row name, config overrides) of every ablation."""
    ego = main_cfg["vla"]["ego_status"]
    head = main_cfg["refine"]["model"]
    # without the ego-status token the refinement head may not see the ego status either
    no_ego_head = ({"refine": {"model": {"base": "vla", "ego_status": False}}}
                   if ego and (head["ego_status"] or head["base"] != "vla") else {})
    kind = main_cfg["refine"]["kind"]
    out = [("refinement", kind, f"refinement: {k}", {"refine": {"kind": k}})
           for k in ("transformer", "lstm", "gru", "none") if k != kind]
    out += [("risky scenes", "with", "without risky counterfactual scenes", {"data": {"use_risky": False}}),
            ("preference fine-tuning", "with", "without preference fine-tuning", {"finetune": {"enabled": False}}),
            ("critic weight", f"omega_Q = {main_cfg['policy']['model']['omega_q']:g}", "omega_Q = 0 (no critic term)",
             {"policy": {"model": {"omega_q": 0.0}}}),
            ("VLA inputs", "with ego status" if ego else "paper inputs",
             "VLA without ego status (paper inputs)" if ego else "VLA with ego status (extension)",
             {"vla": {"ego_status": not ego}, **no_ego_head})]
    if head["base"] != "vla" or head["ego_status"] or head["command"]:
        out.append(("refinement inputs", "extended head", "paper refinement head (+ c, MLP(U) only)",
                    {"refine": {"model": {"base": "vla", "ego_status": False, "command": False, "scale_m": 1.0}}}))
    # the scene tokenizer's size (its codebook; every later stage retrains on its codes, a whole run's
    # time); last, so that the variants above keep their indices (their run folders)
    k = main_cfg["tokenizer"]["model"]["codebook_size"]
    out += [("tokenizer size", f"codebook {k}", f"tokenizer codebook {size}",
             {"tokenizer": {"model": {"codebook_size": size}}}) for size in (k // 2, k * 2)]
    return out


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text.lower()).strip("_")


def ablation_spec(main_file: str, rows: list[tuple[str, str, str, str]], protocol: str, gt_file: str | None) -> str:
    """TOML for ``vdrive-eval ablation``: one axis per ablation, paths relative to reports/."""
    lines = ["# Written by benchmarks/model_vs_baselines.py; regenerate the report with",
             "#   vdrive-eval ablation reports/model_ablation.toml", 'name = "model_ablation"',
             'title = "VDRive (small) ablations on the default synthetic val split"', 'kind = "openloop"',
             f'protocol = "{protocol}"'] + ([f'groundtruth = "{gt_file}"'] if gt_file else []) + \
            ["seed = 0", "bootstrap = 1000"]
    axes: dict[str, tuple[str, list[tuple[str, str]]]] = {}
    for axis, main_label, label, path in rows:
        axes.setdefault(axis, (main_label, [(main_label, main_file)]))[1].append((label, path))
    for axis, (main_label, items) in axes.items():
        lines += ["", "[[axis]]", f'name = "{_slug(axis)}"', f'title = "{axis}"', f'proposed = "{main_label}"',
                  "variants = ["]
        lines += [f'  {{ label = "{lab}", predictions = "{path}" }},' for lab, path in items]
        lines.append("]")
    return "\n".join(lines) + "\n"


METRIC_COLS = ["l2_1s_m", "l2_2s_m", "l2_3s_m", "l2_avg_m", "collision_1s_pct", "collision_2s_pct",
               "collision_3s_pct", "collision_avg_pct"]
COL_TITLES = ["L2 1s (m)", "L2 2s (m)", "L2 3s (m)", "L2 avg (m)", "Col 1s (%)", "Col 2s (%)", "Col 3s (%)",
              "Col avg (%)"]


def inputs_mlp(train, evals: list, seed: int, epochs: int = 3000, hidden: int = 64) -> "list[np.ndarray]":
    """Trajectories [N, T, 2] for each dataset of ``evals`` of one image-free MLP on VDRive's own non-image inputs: the
    ego-status token's (speed, acceleration, yaw rate; from the camera world's current speed and the
    previous sample), the previous action and command and the has-previous flag. Two tanh layers,
    full-batch Adam, MSE; the reference for "the same information as the model without the camera"."""
    import numpy as np
    import torch

    def feats(d):
        has = np.ones(len(d)) if d.has_prev is None else d.has_prev.astype(np.float64)
        return np.concatenate([d.ego_status / np.array([10.0, 3.0, 0.5]), d.prev_action, d.prev_command,
                               has[:, None]], axis=1).astype(np.float32)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny full-batch problem: more threads only wait on each other
    g = torch.Generator().manual_seed(seed)
    x, y = torch.as_tensor(feats(train)), torch.as_tensor(train.trajectory.reshape(len(train), -1))
    mu, sd = x.mean(0), x.std(0) + 1e-6
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, hidden),
                              torch.nn.Tanh(), torch.nn.Linear(hidden, y.shape[1]))
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g) / (p.shape[-1] ** 0.5) if p.dim() > 1 else torch.zeros(p.shape))
    ysd = y.std()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3, weight_decay=1e-4)
    for _ in range(epochs):
        loss = torch.nn.functional.mse_loss(net((x - mu) / sd), y / ysd)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        outs = [(net((torch.as_tensor(feats(d)) - mu) / sd) * ysd).numpy().astype(np.float64).reshape(len(d), -1, 2)
                for d in evals]
    torch.set_num_threads(threads)
    return outs


def trajectory_predictions(traj, tokens, method: str) -> dict:
    """A canonical predictions dict (frame ego) of trajectories ``traj`` [N, T, 2] for ``tokens``."""
    from vdrive_eval.io.formats import PRED_FORMAT, PRED_VERSION

    return {"format": PRED_FORMAT, "version": PRED_VERSION, "method": method, "frame": "ego",
            "predictions": {str(tok): {"trajectory": [[round(float(a), 4), round(float(b), 4)] for a, b in traj[i]]}
                            for i, tok in enumerate(tokens)}}


def world_identity(world, data_dir: Path, version: str, split_gt: dict) -> dict:
    """What a synthetic world is, so that a report names it without the folder it lay in: the synth
    seed, val fraction and scene count of its sidecar ``world`` (:func:`~vdrive_eval.synth.sidecar.load_world`),
    the camera sweep (``vdrive_camera.json``, None without a camera), the samples per split of
    ``split_gt``, and the ``vdrive-eval synth`` command that writes it. The sidecar does not record the
    scene-length range (the command gives the default), so the sample counts are what tells a world of
    other lengths apart."""
    from vdrive_eval.synth.camera import INDEX_NAME, SWEEP_S, load_camera_index

    has_camera = (Path(data_dir) / version / INDEX_NAME).exists()
    sweep = load_camera_index(data_dir, version)["sweep_s"] if has_camera else None
    n, frac = len(world.scenes), world.val_fraction
    command = (f"vdrive-eval synth --scenes {n} --seed {world.seed}" + ("" if frac == 0.25 else f" --val-fraction {frac:g}")
               + ("" if sweep is None else " --camera" + ("" if abs(sweep - SWEEP_S) < 1e-9 else f" --camera-sweep-s {sweep:g}")))
    return {"synth_seed": world.seed, "val_fraction": frac, "scenes": n, "version": version, "camera_sweep_s": sweep,
            "samples": {split: len(gt) for split, gt in split_gt.items()}, "synth_command": command}


def check_held_out(train_world, train_dir: Path, test_world, test_dir: Path, gt_train, gt_test) -> None:
    """InputError unless the test world (sidecar ``test_world``) is other scenes than the training world
    (``train_world``): another synth seed (a world of the same seed starts with the same scenes) and
    no sample token in common."""
    from vdrive_eval.errors import input_error

    if train_world.seed == test_world.seed:
        raise input_error(f"has synth seed {test_world.seed}, the seed of the training world {train_dir}; a world of "
                          "the same seed starts with the same scenes, so it is not held out (use another --seed)",
                          test_dir, field="--test-data")
    common = set(map(str, gt_train.tokens)) & set(map(str, gt_test.tokens))
    if common:
        raise input_error(f"shares {len(common)} sample tokens with the training split of {train_dir} "
                          f"(e.g. {sorted(common)[0]})", test_dir, field="--test-data")


def _row(name: str, summary: dict, seconds: float | None, seed: int | None = None) -> dict:
    m = summary["metrics"]
    return {"method": name, "seed": seed, "n_evaluated": summary["n_evaluated"], "seconds": seconds,
            **{k: m[k] for k in METRIC_COLS}}


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def markdown(rows: list[dict], header: str) -> str:
    """One line per row (a single seed's numbers)."""
    lines = [header, "", "| method | seed | " + " | ".join(COL_TITLES) + " | n | train s |", "|---" * 12 + "|"]
    for r in rows:
        secs = "-" if r["seconds"] is None else f"{r['seconds']:.0f}"
        seed = "-" if r.get("seed") is None else str(r["seed"])
        lines.append(f"| {r['method']} | {seed} | " + " | ".join(_fmt(r[c]) for c in METRIC_COLS)
                     + f" | {r['n_evaluated']} | {secs} |")
    return "\n".join(lines) + "\n"


def aggregate(rows: list[dict]) -> list[dict]:
    """Per method (in first-seen order): mean and sample sd (n - 1) of every metric over its seeds."""
    import statistics

    out: dict[str, dict] = {}
    for r in rows:
        out.setdefault(r["method"], {"method": r["method"], "runs": []})["runs"].append(r)
    for agg in out.values():
        runs = agg["runs"]
        agg["seeds"] = [r.get("seed") for r in runs]
        agg["n_evaluated"] = runs[0]["n_evaluated"]
        secs = [r["seconds"] for r in runs if r["seconds"] is not None]
        agg["seconds_mean"] = statistics.fmean(secs) if secs else None
        for c in METRIC_COLS:
            vals = [r[c] for r in runs]
            agg[c] = {"mean": statistics.fmean(vals), "sd": statistics.stdev(vals) if len(vals) > 1 else None,
                      "values": vals}
    return list(out.values())


def markdown_aggregate(aggs: list[dict], header: str) -> str:
    lines = [header, "", "| method | " + " | ".join(COL_TITLES) + " | seeds | n | train s (mean) |",
             "|---" * 12 + "|"]
    for a in aggs:
        cells = []
        for c in METRIC_COLS:
            m = a[c]
            cells.append(f"{m['mean']:.3f}" + ("" if m["sd"] is None else f" ± {m['sd']:.3f}"))
        seeds = ", ".join("-" if x is None else str(x) for x in a["seeds"])
        secs = "-" if a["seconds_mean"] is None else f"{a['seconds_mean']:.0f}"
        lines.append(f"| {a['method']} | " + " | ".join(cells) + f" | {seeds} | {a['n_evaluated']} | {secs} |")
    return "\n".join(lines) + "\n"


def default_val_within(gt_val, default):
    """``default`` (the embedded default ground truth) when ``gt_val`` holds every one of its samples
    unchanged and more (a larger world of the same seed starts with the default world's scenes), else
    None."""
    import numpy as np

    index = gt_val.index()
    if len(default) == len(gt_val) or not all(str(t) in index for t in default.tokens):
        return None
    sub = gt_val.subset(np.array([index[str(t)] for t in default.tokens]))
    same = (np.array_equal(sub.ego_future_valid, default.ego_future_valid)
            and np.allclose(sub.ego_future, default.ego_future, atol=1e-4, equal_nan=True)
            and np.array_equal(sub.agent_sample, default.agent_sample)
            and np.allclose(sub.agent_future, default.agent_future, atol=1e-4, equal_nan=True))
    return default if same else None


#: the metrics of the paired comparison of the main config with the ego-status MLP
PAIRED_METRICS = ("l2_avg_m", "collision_avg_pct")


def paired_vs_mlp(scored: dict, main_name: str, seeds: list[int], gt, protocol: str) -> list[dict]:
    """For every seed, the main config against the ego-status MLP of the same seed on the same val
    samples (``vdrive-eval compare``'s computation: B - A with a 95 % interval from 1000 scene
    resamples and a paired sign-flip permutation p-value over scenes, seed 0)."""
    from vdrive_eval.io.predictions import predictions_from_dict
    from vdrive_eval.openloop.compare import compare
    from vdrive_eval.openloop.protocol import load_protocol

    proto = load_protocol(protocol)
    out = []
    for seed in seeds:
        a, b = scored.get(("ego-status MLP", seed)), scored.get((main_name, seed))
        if a is None or b is None:
            continue
        res = compare(predictions_from_dict(a, "ego-status MLP"), predictions_from_dict(b, main_name), gt, proto,
                      n_bootstrap=1000, n_permutations=1000, seed=0)
        out.append({"seed": seed, "n_samples": res["n_samples_common"], "n_scenes": res["n_scenes"],
                    **{k: {f: res["metrics"][k][f] for f in ("a", "b", "diff_b_minus_a", "ci_low", "ci_high",
                                                              "p_value")} for k in PAIRED_METRICS}})
    return out


def markdown_paired(paired: list[dict], main_name: str) -> str:
    """The paired comparisons as a markdown table (B = the main config, A = the ego-status MLP)."""
    if not paired:
        return ""
    lines = [f"## {main_name} - ego-status MLP, paired by seed (95 % interval over scenes; p: sign-flip "
             "permutation over scenes)", "",
             "| seed | L2 avg B - A (m) | 95 % interval | p | Col avg B - A (%) | 95 % interval | p |",
             "|---|---|---|---|---|---|---|"]
    for p in paired:
        cells = []
        for k in PAIRED_METRICS:
            m = p[k]
            cells += [f"{m['diff_b_minus_a']:+.3f}", f"[{m['ci_low']:+.3f}, {m['ci_high']:+.3f}]", f"{m['p_value']:.3f}"]
        lines.append(f"| {p['seed']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", required=True, type=Path, help="folder for the dataset (if generated) and the runs")
    ap.add_argument("--data", type=Path, default=None, help="camera world (default: generate the default one)")
    ap.add_argument("--config", default="small")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (config key 'seed')")
    ap.add_argument("--variant-seeds", type=int, default=1,
                    help="how many of --seeds (the first) train every ablation variant")
    ap.add_argument("--variant-index", type=int, nargs="*", default=None,
                    help="train only these variants (indices into variants(), default all)")
    ap.add_argument("--seeded-axes", nargs="*", default=["VLA inputs"],
                    help="ablation axes whose variants train for every seed")
    ap.add_argument("--extra-configs", nargs="*", default=[],
                    help="more configs (packaged names or files), one row each; each reuses the main "
                         "run's unchanged stages")
    ap.add_argument("--extra-seeds", type=int, default=None,
                    help="how many of --seeds (the first) train the --extra-configs (default: all)")
    ap.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    ap.add_argument("--variants", default="all", choices=["all", "main"])
    ap.add_argument("--protocol", default="vdrive")
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "model" / "model_vs_baselines.md")
    ap.add_argument("--predictions-dir", type=Path, default=REPO / "reports" / "model-inputs",
                    help="where the val predictions of every VDRive row and the ground truth go")
    ap.add_argument("--test-data", type=Path, default=None,
                    help="a held-out camera world of other scenes (another synth seed, e.g. `vdrive-eval synth "
                         "--scenes 128 --seed 1 --val-fraction 1 --camera`): every row also predicts its "
                         "--test-split and is scored there (a third split: the head settings were chosen on val)")
    ap.add_argument("--test-split", default="val", help="split of --test-data to score [default: val]")
    args = ap.parse_args(argv)

    import json

    import torch

    from vdrive_eval.openloop import baselines
    from vdrive_eval.openloop.evaluate import evaluate
    from vdrive_eval.io.files import write_json_atomic, write_text_atomic
    from vdrive_eval.io.groundtruth import groundtruth_from_dict
    from vdrive_eval.io.paths import stored_path
    from vdrive_eval.io.nuscenes import build_groundtruth
    from vdrive_eval.io.predictions import predictions_from_dict
    from vdrive_eval.model import pipeline
    from vdrive_eval.model.data import load_model_data

    from vdrive_eval.io.files import check_outputs

    check_outputs({"--out": args.out, "--out's JSON": args.out.with_suffix(".json")},
                  [("--data", args.data), ("--test-data", args.test_data)], {"--predictions-dir": args.predictions_dir})
    args.work.mkdir(parents=True, exist_ok=True)
    from vdrive_eval.synth.default import camera_world

    data_dir, version = camera_world(args.data, args.work)
    gt_val = groundtruth_from_dict(build_groundtruth(data_dir, version, split="val", frame="ego"), "val")
    gt_train = groundtruth_from_dict(build_groundtruth(data_dir, version, split="train", frame="ego"), "train")
    from vdrive_eval.synth.sidecar import load_world

    train_world = load_world(data_dir, version)  # read once: the held-out check and the report's world
    gt_test = test_data = test_dir = test_sidecar = None
    if args.test_data is not None:
        test_dir, test_version = camera_world(args.test_data, args.work)
        gt_test = groundtruth_from_dict(build_groundtruth(test_dir, test_version, split=args.test_split, frame="ego"),
                                        args.test_split)
        test_sidecar = load_world(test_dir, test_version)
        check_held_out(train_world, data_dir, test_sidecar, test_dir, gt_train, gt_test)

    from vdrive_eval.io.groundtruth import default_groundtruth_path
    from vdrive_eval.io.gt_load import load_groundtruth

    default = load_groundtruth(default_groundtruth_path())
    rows, summaries = [], {}
    scored = {}  # (name, seed) -> predictions, for the paired comparisons below
    default_gt = default_val_within(gt_val, default)
    default_tokens = set() if default_gt is None else set(map(str, default_gt.tokens))
    rows_default = []  # the same predictions scored on the default world's val samples only
    rows_test, scored_test = [], {}  # on the held-out test world (--test-data)

    def score(name: str, preds: dict, seconds: float | None, seed: int | None, test: dict | None = None) -> None:
        scored[(name, seed)] = preds
        if default_gt is not None:
            sub = dict(preds, predictions={t: p for t, p in preds["predictions"].items() if t in default_tokens})
            rows_default.append(_row(name, evaluate(predictions_from_dict(sub, name), default_gt,
                                                    args.protocol).summary, seconds, seed))
        if gt_test is not None:
            if test is None:
                raise RuntimeError(f"{name}: no test-world predictions")  # every row below passes them
            scored_test[(name, seed)] = test
            rows_test.append(_row(name, evaluate(predictions_from_dict(test, name), gt_test, args.protocol).summary,
                                  seconds, seed))
        summary = evaluate(predictions_from_dict(preds, name), gt_val, args.protocol).summary
        summaries[f"{name} [seed {seed}]"] = summary
        rows.append(_row(name, summary, seconds, seed))
        print(markdown(rows[-1:], f"## {name}").splitlines()[-1], flush=True)

    score("constant velocity", baselines.constant_velocity(gt_val), None, None,
          None if gt_test is None else baselines.constant_velocity(gt_test))
    for seed in args.seeds:
        t = time.perf_counter()
        mlp = baselines.EgoStatusMLP(seed=seed).fit(gt_train)
        score("ego-status MLP", mlp.predict(gt_val), time.perf_counter() - t, seed,
              None if gt_test is None else mlp.predict(gt_test))

    from vdrive_eval.synth.camera import load_camera_world

    # the camera sweeps are read only when a config to be trained stacks them (a third of the memory)
    base_cfg = pipeline.load_config(args.config)
    configs = [base_cfg, *(pipeline.load_config(c) for c in args.extra_configs)]
    if args.variants == "all":
        configs += [pipeline.load_config(args.config, overrides) for *_, overrides in variants(base_cfg)]
    sweeps = any(c["data"]["camera_sweep"] for c in configs)
    camera = load_camera_world(data_dir, version, images=False)  # one read for the train and val splits
    train_data = load_model_data(data_dir, "train", sweeps=sweeps, world=camera)
    val_data = load_model_data(data_dir, "val", sweeps=sweeps, world=camera)
    if test_dir is not None:
        test_data = load_model_data(test_dir, args.test_split, sweeps=sweeps)
    resumed = []  # runs resumed entirely from --work (their time is the stored one)

    for seed in args.seeds:
        t = time.perf_counter()
        name = "MLP on VDRive's non-image inputs (reference)"
        trajs = inputs_mlp(train_data, [val_data] + ([] if test_data is None else [test_data]), seed)
        score(name, trajectory_predictions(trajs[0], val_data.tokens, "inputs MLP"), time.perf_counter() - t, seed,
              None if test_data is None else trajectory_predictions(trajs[1], test_data.tokens, "inputs MLP"))

    from vdrive_eval.model.checkpoint import RunDir
    from vdrive_eval.model.config import STAGES

    def train_run(cfg: dict, run_dir: Path, reuse_from: Path | None = None) -> float | None:
        if reuse_from is not None and all(RunDir(run_dir).has(stage) for stage in STAGES):
            reuse_from = None  # trained already (e.g. by benchmarks/model_seeds.py): nothing to copy, only resumed
        t = time.perf_counter()
        summary = pipeline.train(cfg, train_data, run_dir, device=args.device, progress=False, reuse_from=reuse_from)
        stamp = run_dir / "bench_train_s.json"
        if all(v == "loaded" for v in summary["stages"].values()):
            resumed.append(stored_path(run_dir, REPO, args.work))  # relative to --work: never absolute
            return json.loads(stamp.read_text())["seconds"] if stamp.exists() else None
        seconds = time.perf_counter() - t
        write_json_atomic(stamp, {"seconds": seconds, "note": "wall time of the stages trained by this run"})
        return seconds

    def predict(run_dir: Path) -> tuple[dict, dict | None]:
        """The run's val predictions and (with --test-data) its test-world predictions."""
        return (pipeline.predictions_file(run_dir, val_data, args.device),
                None if test_data is None else pipeline.predictions_file(run_dir, test_data, args.device))

    args.predictions_dir.mkdir(parents=True, exist_ok=True)
    reports = REPO / "reports"

    def keep(preds: dict, name: str) -> str:
        preds = dict(preds, method=name, meta={k: v for k, v in preds["meta"].items() if k != "run_dir"})
        path = args.predictions_dir / f"{_slug(name)}.json"
        write_json_atomic(path, preds, indent=None)
        return str(Path("..") / path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)

    from vdrive_eval.io.nuscenes import write_groundtruth

    gt_path = None  # the embedded default ground truth, when the data are the default world
    if sorted(map(str, default.tokens)) != sorted(map(str, gt_val.tokens)):
        gt_path = args.predictions_dir / "groundtruth_val.json"
        write_groundtruth(build_groundtruth(data_dir, version, split="val", frame="ego"), gt_path)
    main_name = f"VDRive ({base_cfg['name']})"
    spec_rows, main_file = [], None
    for k, seed in enumerate(args.seeds):
        main_cfg = pipeline.load_config(args.config, {"seed": seed})
        main_dir = args.work / f"run_{main_cfg['name']}_seed{seed}"
        secs = train_run(main_cfg, main_dir)
        preds, test_preds = predict(main_dir)
        score(main_name, preds, secs, seed, test_preds)
        if k == 0:
            main_file = keep(preds, main_name)
        for extra in (args.extra_configs if args.extra_seeds is None or k < args.extra_seeds else []):
            cfg = pipeline.load_config(extra, {"seed": seed})
            run_dir = args.work / f"run_{cfg['name']}_seed{seed}"
            # the stages whose config sections equal the main run's are its own (e.g. small vs
            # small_nav: the same tokenizer, VLA and policy, another refinement head)
            secs = train_run(cfg, run_dir, reuse_from=main_dir)
            preds, test_preds = predict(run_dir)
            score(f"VDRive ({cfg['name']})", preds, secs, seed, test_preds)
        if args.variants != "all":
            continue
        for i, (axis, main_label, name, overrides) in enumerate(variants(main_cfg)):
            if k >= args.variant_seeds and axis not in args.seeded_axes:
                continue
            if args.variant_index is not None and i not in args.variant_index:
                continue
            cfg = pipeline.load_config(args.config, {**overrides, "seed": seed})
            run_dir = args.work / f"variant_{i}_seed{seed}"
            secs = train_run(cfg, run_dir, reuse_from=main_dir)
            preds, test_preds = predict(run_dir)
            score(f"VDRive, {name}", preds, secs, seed, test_preds)
            if k == 0:
                spec_rows.append((axis, main_label, name, keep(preds, f"VDRive, {name}")))
    if args.variants == "all":
        gt_rel = None if gt_path is None else (str(Path("..") / gt_path.relative_to(REPO))
                                               if gt_path.is_relative_to(REPO) else str(gt_path))
        write_text_atomic(reports / "model_ablation.toml", ablation_spec(main_file, spec_rows, args.protocol, gt_rel))
    device = "cuda" if (args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available())) else "cpu"
    n_train = len(train_data)
    world = world_identity(train_world, data_dir, version, {"train": gt_train, "val": gt_val})
    header = (f"# VDRive vs baselines on a camera world of {world['scenes']} scenes (`{world['synth_command']}`; "
              f"val, {len(gt_val)} samples), protocol {args.protocol}\n\n"
              f"L2 and collision averaged over the steps up to each horizon (protocol {args.protocol}); "
              f"config {args.config} (+ {', '.join(args.extra_configs) or 'no other config'}); trained on {device} "
              f"on the train split ({n_train} samples); seeds {', '.join(map(str, args.seeds))}. Cells: mean ± sd "
              "over the seeds listed (sample sd)"
              + (f", the ablation variants of the first {args.variant_seeds} seed(s) only except "
                 f"{', '.join(args.seeded_axes) or 'none'}" if args.variants == "all" else "; no ablation variants")
              + ". 'train s' is the "
              "wall time of the run (variants: only their changed stages) on a shared 2-core machine, so "
              "a loose guide.")
    aggs = aggregate(rows)
    paired = paired_vs_mlp(scored, main_name, args.seeds, gt_val, args.protocol)
    aggs_default = aggregate(rows_default) if rows_default else []
    test_world, aggs_test, paired_test = None, [], []
    if gt_test is not None:
        test_world = dict(world_identity(test_sidecar, test_dir, test_version, {args.test_split: gt_test}),
                          split=args.test_split)
        aggs_test = aggregate(rows_test)
        paired_test = paired_vs_mlp(scored_test, main_name, args.seeds, gt_test, args.protocol)
    text = (markdown_aggregate(aggs, header) + "\n" + markdown_paired(paired, main_name) + "\n"
            + (markdown_aggregate(aggs_default, "## The same predictions on the default world's val samples\n\n"
                                  f"The {len(default_gt)} val samples of the default camera world "
                                  "(`vdrive-eval synth --scenes 32 --seed 0 --camera`), which this world "
                                  "contains unchanged, scored on the embedded ground truth.") + "\n"
               if aggs_default else "")
            + (markdown_aggregate(aggs_test, "## The same models on a held-out test world\n\n"
                                  f"Split {args.test_split} of a world of other scenes "
                                  f"(`{test_world['synth_command']}`: {test_world['scenes']} scenes, "
                                  f"{len(gt_test)} samples), never used for training or for choosing settings.")
               + "\n" + markdown_paired(paired_test, main_name) + "\n" if test_world is not None else "")
            + markdown(rows, "## Every seed"))
    print(text)
    if resumed:
        print(f"(resumed without training, reported with their stored time: {', '.join(resumed)})")
    write_text_atomic(args.out, text)
    write_json_atomic(args.out.with_suffix(".json"), {"rows": rows, "aggregate": [
        {k: v for k, v in a.items() if k != "runs"} for a in aggs], "summaries": summaries,
        "config": base_cfg, "extra_configs": args.extra_configs, "seeds": args.seeds, "world": world,
        "train_samples": n_train, "resumed": resumed, "paired_vs_ego_mlp": paired,
        "aggregate_default_val": [{k: v for k, v in a.items() if k != "runs"} for a in aggs_default],
        **({"test": {"world": test_world, "rows": rows_test, "paired_vs_ego_mlp": paired_test,
                     "aggregate": [{k: v for k, v in a.items() if k != "runs"} for a in aggs_test]}}
           if test_world is not None else {})})
    return 0


if __name__ == "__main__":
    from vdrive_eval.errors import run_main

    raise SystemExit(run_main(main))

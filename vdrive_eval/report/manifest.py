"""The ``manifest`` block of a result: exactly which inputs, protocol and software produced it.

``manifest(...)`` records the toolkit version, the protocol's name and content hash (sha256 of its preset
JSON with sorted keys), the slice definition (when slices were used), the sha256 of every input file, the
split hash (sha256 of the ground truth's sample tokens, sorted, one per line), the numpy / shapely /
Python versions and the UTC time (``SOURCE_DATE_EPOCH`` fixes it, for reproducible files).

:func:`manifest_differences` lists what differs between two results' manifests in what makes numbers
comparable (protocol hash, split, ground truth); ``check`` refuses a baseline that differs unless
``--allow-mismatch`` is given, and then prints the differences.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

from vdrive_eval.coverage import split_sha256  # noqa: F401  (its one owner: the coverage block hashes it too)
from vdrive_eval.io.files import file_sha256  # noqa: F401  (hashed once per content in a process)

MANIFEST_VERSION = 1


def content_sha256(obj: Any) -> str:
    """sha256 of ``obj`` as JSON with sorted keys and no spaces (a content hash independent of layout)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()



def _utc_now() -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    t = float(epoch) if epoch and epoch.strip().lstrip("-").isdigit() else time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def _software() -> dict[str, Any]:
    from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

    import numpy  # noqa: PLC0415

    from vdrive_eval._version import __version__  # noqa: PLC0415

    try:  # from the installed metadata: importing shapely costs a run that does not need it
        shapely_version: str | None = version("shapely")
    except PackageNotFoundError:
        shapely_version = None
    return {"numpy": numpy.__version__, "shapely": shapely_version, "python": platform.python_version(),
            "toolkit": f"vdrive-eval {__version__}"}


InputFiles = dict[str, "Path | str | Sequence[Path | str] | None"]


def _input_files(inputs: InputFiles) -> dict[str, Any]:
    """label -> {path, sha256} for one file, a list of them for several; absent paths and folders are left out
    (a folder is given as the files read from it). The embedded ground truth is named by its package path."""
    from vdrive_eval.io.groundtruth import default_groundtruth_path  # noqa: PLC0415

    default = default_groundtruth_path().resolve()

    def entry(p: Path | str) -> dict[str, str]:
        shown = "vdrive_eval/data/default_gt.json" if Path(p).resolve() == default else str(p)
        return {"path": shown, "sha256": file_sha256(p)}

    files: dict[str, Any] = {}
    for label, p in inputs.items():
        if p is None:
            continue
        if isinstance(p, (str, os.PathLike)):
            if Path(p).is_file():
                files[label] = entry(p)
            continue
        many = [entry(q) for q in p if Path(q).is_file()]
        if many:
            files[label] = many
    return files


def _block(protocol: str, protocol_sha256: str | None, tokens: Iterable[str] | None, inputs: InputFiles,
           groundtruth: str | None, slices: Any = None) -> dict[str, Any]:
    sw = _software()
    return {"version": MANIFEST_VERSION, "toolkit": sw["toolkit"],
            "protocol": protocol, "protocol_sha256": protocol_sha256,
            "slices": None if slices is None else slices.label,
            "slices_sha256": None if slices is None else slices.sha256,
            "ground_truth": groundtruth, "split_sha256": None if tokens is None else split_sha256(tokens),
            "inputs": _input_files(inputs),
            "numpy": sw["numpy"], "shapely": sw["shapely"], "python": sw["python"], "created_utc": _utc_now()}


def manifest(protocol: Any, tokens: Iterable[str], inputs: InputFiles,
             groundtruth: str, slices: Any = None) -> dict[str, Any]:
    """The manifest block of an open-loop result (see the module docstring). ``inputs``: label -> file
    (None: not a file, left out); the embedded default ground truth is named by its package path, never the
    install path."""
    return _block(protocol.label, content_sha256(protocol.to_dict()), tokens, inputs, groundtruth, slices)


def task_manifest(convention: str, definition: Any, units: Iterable[str] | None, inputs: InputFiles) -> dict[str, Any]:
    """The manifest block of a result kind without a protocol file (closed loop, NAVSIM, nuPlan): the
    ``protocol`` entry names the convention used (Bench2Drive ability mode, NAVSIM release, nuPlan challenge
    and fail policy) and ``protocol_sha256`` is the content hash of its definition (``definition``, a JSON-ready
    object; None: no definition to hash). ``units``: the ids of what was expected (routes, tokens, scenarios),
    hashed as the split (None: not known, e.g. closed loop without a route file)."""
    return _block(convention, None if definition is None else content_sha256(definition), units, inputs, None)


#: inputs that define what a result is measured against: two results whose files differ here are not comparable
REFERENCE_INPUTS = ("routes", "split", "two-stage mapping")


def manifest_differences(a: dict[str, Any], b: dict[str, Any], labels: tuple[str, str] = ("baseline", "current")
                         ) -> list[str]:
    """What differs between two results' manifests in what makes their numbers comparable: the protocol
    hash, the split hash, the ground-truth file's sha256 (and label) and the files of :data:`REFERENCE_INPUTS`
    (route file, split file, two-stage mapping). Empty when either has no manifest (a result that predates it)."""
    ma, mb = a.get("manifest"), b.get("manifest")
    if not isinstance(ma, dict) or not isinstance(mb, dict):
        return []
    out = []
    for key, what in (("protocol_sha256", "protocol content"), ("split_sha256", "split (sample tokens)")):
        if ma.get(key) != mb.get(key):
            named = key == "protocol_sha256" and ma.get("protocol") != mb.get("protocol")
            va = f"{ma.get('protocol')} " * named + str(ma.get(key))[:12]
            vb = f"{mb.get('protocol')} " * named + str(mb.get(key))[:12]
            out.append(f"{what} differs: {labels[0]} {va}, {labels[1]} {vb}")
    ga = (ma.get("inputs") or {}).get("ground truth", {}).get("sha256")
    gb = (mb.get("inputs") or {}).get("ground truth", {}).get("sha256")
    if ga != gb or ma.get("ground_truth") != mb.get("ground_truth"):
        out.append(f"ground truth differs: {labels[0]} {ma.get('ground_truth')} ({str(ga)[:12]}), "
                   f"{labels[1]} {mb.get('ground_truth')} ({str(gb)[:12]})")
    for label in REFERENCE_INPUTS:
        fa, fb = (ma.get("inputs") or {}).get(label), (mb.get("inputs") or {}).get(label)
        if (fa or {}).get("sha256") != (fb or {}).get("sha256"):
            def shown(f: Any) -> str:
                return "none" if not f else f"{f.get('path')} ({str(f.get('sha256'))[:12]})"
            out.append(f"{label} file differs: {labels[0]} {shown(fa)}, {labels[1]} {shown(fb)}")
    return out


# ------------------------------------------------------------------ conventions of the kinds without a protocol file

def closedloop_convention(result: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """Bench2Drive: the ability mode (Traffic Signs convention), the Driving-Score denominator and the ability
    table (scenario types per ability) as the definition."""
    from vdrive_eval.closedloop.abilities import ABILITIES  # noqa: PLC0415

    mode, n = result.get("ability_mode"), result.get("n_routes")
    definition = {"benchmark": "Bench2Drive", "ability_mode": mode, "n_routes": n,
                  "abilities": {k: [name, sorted(types)] for k, (name, types) in ABILITIES.items()},
                  "format": result.get("format"), "format_version": result.get("version")}
    return f"Bench2Drive, ability mode {mode}, {n} routes", definition


def navsim_convention(result: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """NAVSIM: the release (version, layout, stages) and its score and aggregation definitions."""
    from vdrive_eval.navsim.layouts import CONVENTIONS  # noqa: PLC0415

    version = result.get("navsim_version")
    conv = CONVENTIONS.get(str(version))
    definition = {"benchmark": "NAVSIM", "navsim_version": version, "navsim_release": result.get("navsim_release"),
                  "layout": result.get("layout"), "stages": result.get("stages"), "headline": result.get("headline"),
                  "score_definition": result.get("score_definition"), "aggregation": result.get("aggregation"),
                  "multipliers": None if conv is None else list(conv.multipliers),
                  "weights": None if conv is None else dict(conv.weights)}
    release = result.get("navsim_release") or version
    return f"NAVSIM {release} ({result.get('layout')}, {result.get('stages')}-stage)", definition


def nuplan_convention(result: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """nuPlan: the challenge's aggregation (multipliers, weights) and the fail policy."""
    definition = {"benchmark": "nuPlan", "challenge": result.get("challenge"),
                  "multipliers": result.get("multipliers"), "weights": result.get("weights"),
                  "default_weight": result.get("default_weight"), "score_definition": result.get("score_definition"),
                  "reference": result.get("reference"), "fail_policy": result.get("fail_policy")}
    return (f"nuPlan {result.get('challenge_label')} ({result.get('challenge')}), fail policy "
            f"{result.get('fail_policy')}"), definition


CONVENTIONS = {"closedloop": closedloop_convention, "navsim": navsim_convention, "nuplan": nuplan_convention}


def result_manifest(result: dict[str, Any], inputs: InputFiles) -> dict[str, Any]:
    """The manifest of a closed-loop, NAVSIM or nuPlan result (``result["kind"]``): its convention and the
    content hash of its definition, the split hash from its coverage block (``expected_sha256``)."""
    label, definition = CONVENTIONS[str(result["kind"])](result)
    cov = result.get("coverage") or {}
    m = task_manifest(label, definition, None, inputs)
    m["split_sha256"] = cov.get("expected_sha256")
    return m


def nuplan_run_files(folders: Iterable[str | os.PathLike]) -> list[Path]:
    """The files of nuPlan run folders that are read: metrics/**/*.parquet, runner_report.parquet,
    aggregator_metric/*.parquet."""
    out: list[Path] = []
    for f in folders:
        p = Path(f)
        out += sorted((p / "metrics").rglob("*.parquet")) if (p / "metrics").is_dir() else []
        out += [p / "runner_report.parquet"] if (p / "runner_report.parquet").is_file() else []
        out += sorted((p / "aggregator_metric").glob("*.parquet")) if (p / "aggregator_metric").is_dir() else []
    return out


def slices_manifest(slices: Any, tokens: Iterable[str], inputs: InputFiles, groundtruth: str) -> dict[str, Any]:
    """The manifest of ``vdrive-eval slices`` output: no metric protocol is involved, so the ``protocol`` entry
    is the slice definition itself (its label and content hash, also in ``slices`` / ``slices_sha256``)."""
    return _block(slices.label, slices.sha256, tokens, inputs, groundtruth, slices)


def ablation_manifest(spec: Any, result: dict[str, Any], tokens: Iterable[str] | None,
                      gt_file: Path | None) -> dict[str, Any]:
    """The manifest of an ablation's results.json: the spec, every variant's files, the ground truth (open
    loop) or route file (closed loop), and the protocol (open loop) or Bench2Drive ability mode (closed loop)."""
    from vdrive_eval.closedloop.load import files_read  # noqa: PLC0415

    inputs: InputFiles = {"spec": spec.source}
    for axis in spec.axes:
        for v in axis.variants:
            p = Path(v.path)
            inputs[f"variant {axis.name}/{v.label}"] = files_read([p]) if p.is_dir() else p
    if spec.kind == "openloop":
        from vdrive_eval.openloop.protocol import load_protocol  # noqa: PLC0415

        inputs["ground truth"] = gt_file
        p = Path(spec.protocol)
        inputs["protocol"] = p if p.is_file() else None
        return manifest(load_protocol(spec.protocol), tokens or [], inputs, str(result.get("ground_truth")))
    from vdrive_eval.closedloop.abilities import ABILITIES  # noqa: PLC0415

    inputs["routes"] = spec.routes
    definition = {"benchmark": "Bench2Drive", "ability_mode": spec.ability_mode,
                  "abilities": {k: [name, sorted(types)] for k, (name, types) in ABILITIES.items()}}
    return task_manifest(f"Bench2Drive, ability mode {spec.ability_mode}", definition, tokens, inputs)

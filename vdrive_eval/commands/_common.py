"""Options and helpers shared by the commands that need ground truth or write output."""

from __future__ import annotations

import gc
from pathlib import Path
from typing import Callable

import click

from vdrive_eval.io.groundtruth import GroundTruth
from vdrive_eval.io.splits import DEFAULT_SPLIT, DEFAULT_VERSION, SPLIT_NAMES
from vdrive_eval.openloop.result import DEFAULT_GT_LABEL  # noqa: F401  (the label has one owner)


def gt_options(func: Callable) -> Callable:
    """``--gt FILE`` or ``--dataroot DIR --version V --split S``; default: the embedded data."""
    func = click.option("--split", type=click.Choice(SPLIT_NAMES), default=DEFAULT_SPLIT, show_default=True,
                        help="Scene split with --dataroot (the same default as gt build).")(func)
    func = click.option("--version", "nusc_version", default=DEFAULT_VERSION, show_default=True,
                        help="nuScenes version folder with --dataroot.")(func)
    func = click.option("--dataroot", type=click.Path(file_okay=False, path_type=Path),
                        help="nuScenes root: build the ground truth from its tables.")(func)
    func = click.option("--gt", "gt_path", type=click.Path(dir_okay=False, path_type=Path),
                        help="Ground-truth file (vdrive-eval gt build). Default: the embedded synthetic val split.")(func)
    return func


def resolve_groundtruth(gt_path: Path | None, dataroot: Path | None, nusc_version: str, split: str) -> GroundTruth:
    """The ground truth named by :func:`gt_options` (:func:`vdrive_eval.openloop.inputs.groundtruth_from`)."""
    from vdrive_eval.openloop.inputs import groundtruth_from  # noqa: PLC0415

    if gt_path is not None and dataroot is not None:
        raise click.UsageError("give either --gt or --dataroot, not both")
    # the ground truth lives as long as the command and holds no reference cycles: the cyclic collector
    # is off while it is read and frozen over it afterwards, so that its millions of objects are never
    # walked (at 20,000 samples the walks took half of the scoring, and a first walk as soon as the
    # collector came back on a twentieth of a cached run)
    from vdrive_eval.io.json_fast import collector_paused  # noqa: PLC0415

    with collector_paused():
        try:
            return groundtruth_from(gt_path, dataroot, nusc_version, split, progress=True)
        finally:
            gc.freeze()  # before the collector is back on


def gt_inputs(gt_path: Path | None, dataroot: Path | None, nusc_version: str) -> list[tuple[str, Path | None]]:
    """The files :func:`resolve_groundtruth` will read, labelled for :func:`guard_outputs`."""
    if gt_path is None and dataroot is None:
        from vdrive_eval.io.groundtruth import default_groundtruth_path  # noqa: PLC0415

        return [("the embedded ground truth", default_groundtruth_path())]
    # the tables of one version folder: a whole dataroot also holds millions of sensor files
    return [("--gt", gt_path), ("--dataroot", Path(dataroot) / nusc_version if dataroot is not None else None)]


def file_or_none(value: str | Path | None) -> Path | None:
    """``value`` as a Path when it names an existing file (a protocol may be a name or a file)."""
    if value is None:
        return None
    p = Path(value)
    return p if p.is_file() else None


def guard_outputs(outputs, inputs, folders=()) -> None:
    """Refuse (exit 2, naming both paths) when an output would overwrite an input.

    See :func:`vdrive_eval.io.files.check_outputs`; called by every command before it reads anything.
    """
    from vdrive_eval.io.files import check_outputs  # noqa: PLC0415

    check_outputs(outputs, inputs, folders)


def emit(text: str, out: Path | None) -> None:
    """Print ``text`` or write it atomically to ``out``."""
    if out is None:
        click.echo(text, nl=False)
    else:
        from vdrive_eval.io.files import write_text_atomic  # noqa: PLC0415

        write_text_atomic(out, text)
        click.echo(f"wrote {out}", err=True)

"""The ``vdrive-eval`` command line: one click group, each command a thin wrapper.

Commands live in ``vdrive_eval/commands/<name>.py`` and are imported only when used, so that
``vdrive-eval --help`` stays fast and the metric commands never import torch. A command turns
library :class:`~vdrive_eval.errors.InputError` into ``Error: ...`` and exit status 2 through
:class:`VdriveGroup`, which does the same for an ``OSError`` that names a path (a permission error
while writing a run folder: one line naming the path, never a traceback).
"""

from __future__ import annotations

import gc
import importlib
import sys

import click

from vdrive_eval._version import __version__
from vdrive_eval.errors import InputError

#: command name -> "module:function"; add one line per command.
COMMANDS: dict[str, str] = {
    "openloop": "vdrive_eval.commands.openloop:openloop",
    "gt": "vdrive_eval.commands.gt:gt",
    "synth": "vdrive_eval.commands.synth:synth",
    "protocols": "vdrive_eval.commands.protocols:protocols",
    "baseline": "vdrive_eval.commands.baseline:baseline",
    "train": "vdrive_eval.commands.train:train",
    "run": "vdrive_eval.commands.run:run",
    "closedloop": "vdrive_eval.commands.closedloop:closedloop",
    "convert": "vdrive_eval.commands.convert:convert",
    "published": "vdrive_eval.commands.published:published",
    "table": "vdrive_eval.commands.table:table",
    "compare": "vdrive_eval.commands.compare:compare",
    "ablation": "vdrive_eval.commands.ablation:ablation",
    "check": "vdrive_eval.commands.check:check",
    "rewards": "vdrive_eval.commands.rewards:rewards",
    "plot": "vdrive_eval.commands.plot:plot",
    "explore": "vdrive_eval.commands.explore:explore",
    "navsim": "vdrive_eval.commands.navsim:navsim",
    "nuplan": "vdrive_eval.commands.nuplan:nuplan",
    "slices": "vdrive_eval.commands.slices:slices",
}


class VdriveGroup(click.Group):
    """A click group that loads commands lazily and maps InputError to exit status 2."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        target = COMMANDS.get(name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        return getattr(importlib.import_module(module_name), attr)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except InputError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(2)
        except OSError as exc:
            # the file system refused (permissions, a read-only or full disk, a name too long): one
            # line naming the path, as for bad input. Errors without a path are bugs and stay visible.
            message = os_error_message(exc)
            if message is None:
                raise
            click.echo(f"Error: {message}", err=True)
            sys.exit(2)
        finally:
            # a command froze the collector over its ground truth (commands/_common.py): what it froze
            # goes back to the collector once the command is done (a process that goes on, such as a
            # test run or a program calling main, gets its memory back)
            gc.unfreeze()


def os_error_message(exc: OSError) -> str | None:
    """``path: reason`` for an OSError that names a path (PermissionError, ENOSPC, EROFS...), else None."""
    if exc.filename is None:
        return None
    reason = exc.strerror or type(exc).__name__
    other = f" -> {exc.filename2}" if exc.filename2 is not None else ""
    return f"{exc.filename}{other}: cannot access: {reason}"


@click.group(cls=VdriveGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="vdrive-eval")
def main() -> None:
    """Evaluate driving planners the way papers report them.

    Every number names the metric convention (protocol) that produced it; see METRICS.md.

    Bad input stops with one line (file, record, field) and exit status 2. Outputs are written
    atomically, missing parent folders are created, and an output that would overwrite one of the
    command's inputs is refused (docs/errors.md).

    \b
    Example:
      vdrive-eval openloop predictions/constant_velocity.json
    """

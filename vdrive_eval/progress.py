"""One rich progress bar for every long command, on stderr (a no-op when stderr is not a terminal)."""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator

Update = Callable[..., None]


@contextlib.contextmanager
def progress_bar(description: str) -> Iterator[Update | None]:
    """Yield ``update(done, total, what=None)``, or None off a terminal.

    ``what`` replaces the description (e.g. the file being read). A ``done`` smaller than the
    previous one starts a new bar, so one callback can report several stages in turn.
    """
    from rich.console import Console  # noqa: PLC0415

    console = Console(stderr=True)
    if not console.is_terminal:
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn  # noqa: PLC0415

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, transient=True) as bar:
        state = {"task": bar.add_task(description, total=None), "done": 0}

        def update(done: int, total: int, what: str | None = None) -> None:
            if done < state["done"]:
                state["task"] = bar.add_task(description, total=total)
            state["done"] = done
            bar.update(state["task"], completed=done, total=total,
                       **({"description": what if len(what) <= 50 else "..." + what[-47:]} if what else {}))

        yield update

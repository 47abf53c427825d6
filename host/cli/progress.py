"""The CLI's one progress display, on stderr: a rich bar on a terminal, plain lines otherwise.

``play``, ``sweep``, ``compare`` and ``faults`` all show their progress through here, so the
bar's columns and the lines' form are the same everywhere; stdout stays for results.
rich is imported only when a bar is shown.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID

__all__ = ["Bar", "BatchLines", "bar", "line", "on_terminal"]


def on_terminal() -> bool:
    """Whether stderr is a terminal (a bar), or a pipe, a file or CI (lines)."""
    return sys.stderr.isatty()


def line(text: str) -> None:
    """One progress line on stderr, at once (also above a live bar: rich redirects stderr)."""
    print(text, file=sys.stderr, flush=True)


class Bar:
    """A live progress bar (one rich task); ``update`` takes what changed, None for the rest."""

    def __init__(self, progress: Progress, task: TaskID) -> None:
        self._progress = progress
        self._task = task

    def update(
        self,
        *,
        completed: int | None = None,
        total: int | None = None,
        description: str | None = None,
    ) -> None:
        self._progress.update(self._task, total=total, completed=completed, description=description)


@contextlib.contextmanager
def bar(
    label: str,
    total: int | None,
    *,
    unit: str | None = None,
    elapsed: bool = False,
    remaining: bool = False,
    described: bool = False,
    description: str = "",
    transient: bool = False,
) -> Iterator[Bar]:
    """A bar on stderr: ``label``, the bar, done/total (with ``unit``, or "M/N"), then the
    time elapsed, the time remaining and the task's description if asked for; ``total`` None
    until known. A ``transient`` bar is cleared when it ends."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns: list[str | ProgressColumn] = [
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        TextColumn(f"{{task.completed}}/{{task.total}} {unit}") if unit else MofNCompleteColumn(),
    ]
    if elapsed:
        columns.append(TimeElapsedColumn())
    if remaining:
        columns.append(TimeRemainingColumn())
    if described:
        columns.append(TextColumn("{task.description}"))
    with Progress(*columns, transient=transient) as progress:
        yield Bar(progress, progress.add_task(description, total=total))


class BatchLines:
    """The plain progress lines of a resumable batch (``faults``; ``compare`` off a terminal):
    one line for the runs an earlier invocation finished (``start``, as ``on_start``), then
    one per run this one runs (``line``, as ``progress``)."""

    def __init__(self, command: str, out: Path) -> None:
        self._command = command
        self._out = out
        self.reused = 0

    def start(self, total: int, already: int) -> None:
        self.reused = already
        if already:
            line(
                f"{self._command}: {already} of {total} runs already finished in {self._out}: "
                "not run again"
            )

    def line(self, done: int, total: int, row: Mapping[str, Any]) -> None:
        if done > self.reused:
            line(f"{self._command}: {done}/{total} {row['run_id']}: {row['status']}")

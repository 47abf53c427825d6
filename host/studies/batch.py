"""A resumable batch of bench runs (``canarm compare``, ``canarm faults``): a pool of worker
processes that an interrupt stops in order, keeping every run that finished; where a resumed
batch starts (the rows that still apply); and its plain progress lines.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from host.studies.store import forget_run

__all__ = ["BatchInterrupted", "resume", "run_in_workers"]


class BatchInterrupted(KeyboardInterrupt):
    """``compare`` or ``faults`` stopped by an interrupt. ``rows``: the runs that finished
    (reused ones included), in run order, already written to the command's CSV files;
    ``total``: how many runs there were."""

    def __init__(self, rows: list[dict[str, Any]], total: int) -> None:
        super().__init__(f"{len(rows)} of {total} runs finished")
        self.rows = rows
        self.total = total


# --- the worker processes ------------------------------------------------------------------

_stop: Any = None
"""In a worker process: the batch's stop event (set once the batch is interrupted)."""


def _worker_init(stop: Any, then: Callable[[], None] | None) -> None:
    # A terminal's Ctrl-C reaches every process of its group, the workers too. Between runs
    # a worker ignores it (the parent stops the batch, in order); during one it stops the
    # run (_in_worker), which is then not a result.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    global _stop
    _stop = stop
    if then is not None:
        then()


def _in_worker(run: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any] | None:
    if _stop is not None and _stop.is_set():
        return None  # queued before the interrupt, not started: never started
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return run(*args)
    except KeyboardInterrupt:
        if _stop is not None:
            _stop.set()  # before this worker (or another) can take up its next run
        raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_in_workers(
    run: Callable[..., dict[str, Any]],
    jobs: Sequence[tuple[Any, ...]],
    workers: int,
    initializer: Callable[[], None] | None,
    finished: Callable[[int, dict[str, Any]], None],
    progress: Callable[[int, dict[str, Any]], None],
    broken: Callable[[int, Exception], dict[str, Any]],
) -> None:
    """``run(*jobs[i])`` for every job in a pool of ``workers`` processes (``run`` returns
    the run's row and never raises for a run that fails). As each run ends, in this process:
    ``finished(i, row)`` (recording it), then ``progress(i, row)``; a run that raised gets
    the row ``broken(i, exc)``. A KeyboardInterrupt (in this process, a callback's included,
    or from a run: a terminal's Ctrl-C reaches the workers, and the runs going stop) ends the
    batch: no run starts any more, the runs still going are waited for, those of them that
    finished are handed to ``finished`` (progress is not reported any more), and the
    KeyboardInterrupt is raised again. A run that was interrupted has no row."""
    ctx = multiprocessing.get_context()
    stop = ctx.Event()
    collected: set[Future[dict[str, Any] | None]] = set()

    def collect(future: Future[dict[str, Any] | None], i: int) -> dict[str, Any] | None:
        try:
            row = future.result()
        except KeyboardInterrupt:
            raise  # the run was stopped half way (Ctrl-C): not a result
        except Exception as exc:  # the worker died, or the run itself broke
            row = broken(i, exc)
        if row is not None:
            finished(i, row)
        # Only now: an interrupt before this line (in finished too) leaves the future to the
        # except path below, which hands its row to finished (again, if finished had
        # recorded it already: the same row, written the same way).
        collected.add(future)
        return row

    with ProcessPoolExecutor(
        max_workers=max(1, min(workers, len(jobs))),
        mp_context=ctx,
        initializer=_worker_init,
        initargs=(stop, initializer),
    ) as pool:
        futures = {pool.submit(_in_worker, run, *job): i for i, job in enumerate(jobs)}
        try:
            for future in as_completed(futures):
                row = collect(future, futures[future])
                if row is not None:
                    progress(futures[future], row)
        except KeyboardInterrupt:
            stop.set()
            left = [f for f in futures if f not in collected]
            for future in left:
                future.cancel()  # those not handed to a worker yet
            for future in as_completed(left):  # a second interrupt abandons them
                if not future.cancelled():
                    with contextlib.suppress(KeyboardInterrupt):
                        collect(future, futures[future])
            raise


def resume(
    runs: Path,
    run_ids: Sequence[str],
    reusable: Callable[[int], dict[str, Any] | None],
    progress: Callable[[int, int, dict[str, Any]], None] | None,
    on_start: Callable[[int, int], None] | None,
) -> tuple[dict[int, dict[str, Any]], Callable[[dict[str, Any]], None]]:
    """Where a resumed batch (compare, a fault campaign) starts: the rows a previous
    invocation finished that still apply (``reusable(i)``), by run index; every other run's
    old row and trace deleted (``forget_run``); ``on_start(total, reused)`` told; and the
    ``tick(row)`` that counts a run as done for ``progress`` (the caller ticks the reused
    rows first)."""
    done: dict[int, dict[str, Any]] = {}
    for i in range(len(run_ids)):
        row = reusable(i)
        if row is not None:
            done[i] = row
    for i, run_id in enumerate(run_ids):
        if i not in done:
            forget_run(runs, run_id)
    if on_start is not None:
        on_start(len(run_ids), len(done))
    count = 0

    def tick(row: dict[str, Any]) -> None:
        nonlocal count
        count += 1
        if progress is not None:
            progress(count, len(run_ids), row)

    return done, tick

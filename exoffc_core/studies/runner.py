"""Runs a ``SweepSpec``'s chunks on the local cores or on a Dask cluster, with a progress bar and an ETA.

The same function (``sweep.run_chunk``) runs every chunk wherever it runs, so the rows of a study
do not depend on where it ran. Dask (``dask.distributed``) is the optional extra ``cluster``:
``pip install 'exoffc[cluster]'``; nothing else of exoffc imports it.
"""

from __future__ import annotations

import collections
import concurrent.futures
import multiprocessing
import os
import sys
import time
import uuid
from collections.abc import Callable
from typing import TextIO

from exoffc_core.batch import kernels as batch_kernels
from exoffc_core.errors import ExoffcError
from exoffc_core.studies.sweep import Chunk, SweepSpec, check_timings, run_chunk


class SweepError(ExoffcError):
    """A study that could not run (a worker failed, the cluster was unreachable); no partial result is written."""


class Progress:
    """A one-line progress bar with elapsed time and an ETA, written to ``stream`` at most every ``every`` s.

    On a terminal the line is redrawn in place; elsewhere (a log, a pipe) a new line per update.
    """

    def __init__(self, total: int, stream: TextIO | None = None, every: float = 0.5, width: int = 30) -> None:
        self.total, self.done = total, 0
        self.stream = sys.stderr if stream is None else stream
        self.every, self.width = every, width
        self.t0 = time.perf_counter()
        self._last = float("-inf")
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, amount: int, note: str = "", force: bool = False) -> None:
        """Advance by ``amount``; redraw if ``force`` or ``every`` seconds have passed since the last draw."""
        self.done = min(self.total, self.done + amount)
        now = time.perf_counter()
        if not force and now - self._last < self.every:
            return
        self._last = now
        self.stream.write(("\r" if self._tty else "") + self.line(now - self.t0, note) + ("" if self._tty else "\n"))
        self.stream.flush()

    def close(self) -> None:
        """End the line (on a terminal)."""
        if self._tty:
            self.stream.write("\n")
            self.stream.flush()

    def line(self, elapsed: float, note: str = "") -> str:
        frac = self.done / self.total if self.total else 1.0
        filled = int(frac * self.width)
        eta = elapsed * (1.0 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * filled + "." * (self.width - filled)
        return (f"[{bar}] {100 * frac:5.1f} %  {_clock(elapsed)} elapsed, ETA {_clock(eta)}"
                + (f"  {note}" if note else ""))  # fmt: skip


def _clock(seconds: float) -> str:
    if seconds != seconds:  # NaN
        return "--:--"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60:d}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m:02d}:{s:02d}"


PROGRESS_TOPIC = "exoffc-sweep-progress"
"""The Dask event topic a chunk's progress goes out on (``Worker.log_event``)."""
_queue = None  # a worker process's progress queue (set by ``_init_worker``)


def _init_worker(queue, threads: int) -> None:
    global _queue
    _queue = queue
    # The pool's processes share the cores: each runs its kernels on its share, not on all of them.
    batch_kernels.set_threads(threads)


def _chunk_in_worker(spec: SweepSpec, chunk: Chunk) -> list[dict]:
    queue = _queue
    return run_chunk(spec, chunk, None if queue is None else lambda n: queue.put((chunk, n)))


def _chunk_on_dask(spec: SweepSpec, chunk: Chunk) -> list[dict]:
    from distributed import get_worker

    worker = get_worker()
    batch_kernels.set_threads(1)  # a Dask worker thread is a core: one chunk per thread
    return run_chunk(spec, chunk, lambda n: worker.log_event(PROGRESS_TOPIC, (chunk.gain_index, chunk.start, n)))


Emit = Callable[[str, Chunk, object], None]
"""Called with ("progress", chunk, leg-steps done since its last report) or ("done", chunk, its rows)."""


def _in_process(spec: SweepSpec, chunks: list[Chunk], emit: Emit) -> None:
    for c in chunks:

        def progress(n: int, c: Chunk = c) -> None:
            emit("progress", c, n)

        emit("done", c, run_chunk(spec, c, progress))


def _local(spec: SweepSpec, chunks: list[Chunk], workers: int, emit: Emit) -> None:
    # spawn: a clean interpreter per worker, whatever threads the caller runs.
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    threads = max(1, (os.cpu_count() or 1) // workers)
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                                initargs=(queue, threads)) as pool:  # fmt: skip
        pending = {pool.submit(_chunk_in_worker, spec, c): c for c in chunks}
        try:
            while pending:
                done, _ = concurrent.futures.wait(pending, timeout=0.2, return_when=concurrent.futures.FIRST_COMPLETED)
                while not queue.empty():
                    emit("progress", *queue.get_nowait())
                for fut in done:
                    emit("done", pending.pop(fut), fut.result())
        except BaseException:
            for f in pending:
                f.cancel()
            raise


def _dask(spec: SweepSpec, chunks: list[Chunk], address: str, emit: Emit) -> None:
    try:
        import distributed
    except ImportError:
        raise SweepError("--dask needs Dask distributed: pip install 'exoffc[cluster]'") from None
    try:
        client = distributed.Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    by_start = {(c.gain_index, c.start): c for c in chunks}
    reports: collections.deque = collections.deque()  # appended on the client's event-loop thread
    try:
        client.subscribe_topic(PROGRESS_TOPIC, lambda event: reports.append(event[1]))
        spec_future = client.scatter(spec, broadcast=True)
        pending = {client.submit(_chunk_on_dask, spec_future, c, pure=False, key=f"exoffc-chunk-{uuid.uuid4().hex}"): c
                   for c in chunks}  # fmt: skip
        try:
            while pending:
                try:
                    distributed.wait(list(pending), timeout=0.2, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    pass
                while reports:
                    g, start, n = reports.popleft()
                    emit("progress", by_start[(g, start)], n)
                for fut in [f for f in pending if f.done()]:
                    emit("done", pending.pop(fut), fut.result())
        except BaseException:
            client.cancel(list(pending))
            raise
    finally:
        client.unsubscribe_topic(PROGRESS_TOPIC)
        client.close()


def run_sweep(
    spec: SweepSpec,
    workers: int | None = None,
    dask_address: str | None = None,
    progress: Progress | None = None,
    on_chunk: Callable[[Chunk], None] | None = None,
) -> list[dict[str, object]]:
    """Every row of the study, ordered by gain set then patient.

    Args:
        spec: The study.
        workers: Local worker processes (default: this machine's cores); ignored with ``dask_address``.
        dask_address: A Dask scheduler, e.g. ``tcp://scheduler:8786``: the chunks run on its workers.
        progress: Advanced by the leg-steps each chunk reports while it runs (every second of loop time).
        on_chunk: Called with each completed chunk.

    Raises:
        GainSetNotAllowed: a gain set's timing is one some patient's path was not made for (``sweep.check_timings``),
            before anything runs.
        SweepError: a chunk failed (its error is given) or the cluster could not be reached.
    """
    check_timings(spec)
    chunks = spec.chunks()
    ticks = round(spec.duration * spec.rate_hz)
    workers = max(1, workers or os.cpu_count() or 1)
    by_chunk: dict[Chunk, list[dict]] = {}
    reported: dict[Chunk, int] = collections.defaultdict(int)

    def emit(kind: str, chunk: Chunk, payload: object) -> None:
        if kind == "progress":
            # a report may arrive after its chunk's rows: never count past the chunk's size
            left = chunk.size * ticks - reported[chunk]
            n = 0 if chunk in by_chunk else min(int(payload), left)  # type: ignore[call-overload]  # a progress report's payload is its leg-step count
        else:
            by_chunk[chunk] = payload  # type: ignore[assignment]  # a done report's payload is its chunk's rows
            n = chunk.size * ticks - reported[chunk]
            if on_chunk is not None:
                on_chunk(chunk)
        reported[chunk] += n
        if progress is not None:
            progress.update(n, f"{len(by_chunk)}/{len(chunks)} chunks", force=kind == "done")

    try:
        if dask_address:
            _dask(spec, chunks, dask_address, emit)
        elif workers == 1:
            _in_process(spec, chunks, emit)
        else:
            _local(spec, chunks, workers, emit)
    except ExoffcError:
        raise
    except Exception as exc:
        raise SweepError(f"a chunk of the study failed: {type(exc).__name__}: {exc}") from exc
    if progress is not None:
        progress.close()
    order = sorted(chunks, key=lambda c: (c.gain_index, c.start))
    return [row for c in order for row in by_chunk[c]]

"""Where a sweep's chunks run: this process, forked workers (:class:`LocalRunner`), or a
Dask distributed cluster (:func:`connect`, :func:`run_dask`). A chunk's figures do not
depend on where it ran."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from ..errors import PipelineError

if TYPE_CHECKING:
    from ..analysis.sweep import Chunk, Row
    from ..evaluate.batch import Structure


def _warm(chunk_list: Sequence[Chunk]) -> None:
    """Compile each structure's kernel here, before workers are forked (they inherit it)."""
    from ..evaluate.batch import kernel, kernel_structures, needs_compile, numba_available

    if not numba_available():
        return
    seen = set()
    for chunk in chunk_list:
        jobs = [(job.stage, job.controller) for job in chunk.jobs]
        for structure in kernel_structures(jobs, chunk.shared):
            if structure not in seen:
                seen.add(structure)
                if needs_compile(structure):
                    # A cold start: said, once per structure (a warm one says nothing).
                    print(compile_note(structure), file=sys.stderr, flush=True)
                kernel(structure)


def compile_note(structure: Structure) -> str:
    """The cold start's line: where numba keeps the kernel, or, where the cache cannot
    be used (warned of already, with the reason), that the next sweep compiles again."""
    from ..evaluate.batch import kernel_file

    path = kernel_file(structure)
    if path is None:
        return (
            "sweep: compiling the batch kernel in memory (no cache: the next sweep "
            "compiles it again)"
        )
    return (
        f"sweep: compiling the batch kernel (once: numba keeps it in {path.parent} for the "
        "next sweep)"
    )


def _quiet_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    # A worker is forked with the parent's handlers, which turn SIGTERM into an
    # exception (cli.signals_end_the_run); the pool stops its workers with SIGTERM, and
    # a worker that caught it would never end (seen: the sweep hung after Ctrl-C).
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_DFL)


class LocalRunner:
    """Chunks on this process or on forked workers, a round at a time. The workers are
    forked once, after the first round's kernels are compiled here (they inherit them;
    a structure first seen in a later round is compiled by the worker that meets it)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool: Any = None
        self.warmed = False

    def run(self, chunk_list: Sequence[Chunk], on_rows: Callable[[list[Row]], None]) -> None:
        from ..analysis.sweep import run_chunk

        if not self.warmed:
            _warm(chunk_list)
            self.warmed = True
        if self.pool is None and self.workers > 1 and len(chunk_list) > 1 and hasattr(os, "fork"):
            import multiprocessing

            self.pool = multiprocessing.get_context("fork").Pool(
                self.workers, initializer=_quiet_worker
            )
        if self.pool is None:
            for chunk in chunk_list:
                on_rows(run_chunk(chunk))
            return
        for rows in self.pool.imap_unordered(run_chunk, chunk_list):
            on_rows(rows)

    def close(self, *, interrupted: bool) -> None:
        if self.pool is None:
            return
        if interrupted:
            self.pool.terminate()
        else:
            self.pool.close()
        self.pool.join()


def connect(address: str) -> Any:
    """A Dask client of the scheduler at ``address``, or a PipelineError saying why not."""
    try:
        from distributed import Client
    except ImportError:
        raise PipelineError(
            "--scheduler needs Dask distributed, which is not installed here: "
            "pip install 'dask[distributed]' (the package's cluster extra)"
        ) from None
    _probe(address)
    try:
        return Client(address, timeout="5s", set_as_default=False)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        raise PipelineError(f"--scheduler {address}: cannot reach the scheduler ({exc})") from None


DASK_SCHEDULER_PORT = 8786


def _probe(address: str) -> None:
    """PipelineError unless something listens at a tcp:// ``address``. A Client whose
    connection fails is left half made, and its ``__del__`` then printed a TimeoutError
    traceback at exit after the error line (issue 25, R6); a plain socket leaves
    nothing behind."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme != "tcp":
        return  # another transport (tls://, inproc://): the Client says what is wrong
    try:
        host, port = parts.hostname, parts.port or DASK_SCHEDULER_PORT
    except ValueError as exc:
        raise PipelineError(f"--scheduler {address}: not an address ({exc})") from None
    if not host:
        raise PipelineError(f"--scheduler {address}: no host in the address")
    try:
        socket.create_connection((host, port), timeout=5.0).close()
    except OSError as exc:
        raise PipelineError(
            f"--scheduler {address}: cannot reach the scheduler at {host}:{port} "
            f"({exc.strerror or exc})"
        ) from None


def run_dask(
    client: Any, chunk_list: Sequence[Chunk], on_rows: Callable[[list[Row]], None]
) -> None:
    from distributed import as_completed

    from ..analysis.sweep import run_chunk

    futures = client.map(run_chunk, chunk_list, pure=False)
    try:
        for future in as_completed(futures, loop=client.loop):  # type: ignore[no-untyped-call]
            on_rows(future.result())
    except BaseException:
        client.cancel(futures)
        raise

"""Where the design studies run: a dask.distributed cluster, local or given by its address.

One place starts and closes the cluster that ``stability_map``, ``sweep`` and ``reliability``
evaluate on. By default it is a ``LocalCluster`` of one single-threaded worker process per core,
bound to the loopback interface (127.0.0.1), its HTTP endpoints too; ``--scheduler ADDRESS``
connects to an existing scheduler instead (``dask scheduler`` and ``dask worker ADDRESS`` on the
machines, or any deployment dask supports), and the same code runs there.

Work is sent as batches of configurations, one task each, so that the scheduler's cost per task
(a few milliseconds, ``bench/studies.py``) stays small beside the engine's 1 to 30 ms per
configuration. At most a few tasks per worker are in flight at once, and their results are
handed on as they complete: a sweep of any size holds only those in memory. A worker that dies
takes its running tasks with it; the scheduler runs them again on the other workers (up to
``distributed.scheduler.allowed-failures`` times for one task), so nothing is lost. BLAS is kept
to one thread in every task: the engine's matrices are small (16 to 200 rows), where threads only
add overhead, and the workers would compete for the cores.

This module imports dask only inside its functions: a tool that refuses its arguments does not
wait for it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
import logging
import math
import os
import sys
import tempfile
from typing import Any, TextIO, TYPE_CHECKING

if TYPE_CHECKING:
    from distributed import Client

# Tasks in flight per worker: enough that a worker never waits for the client between two
# tasks, few enough that results do not pile up.
IN_FLIGHT_PER_WORKER = 4
# Tasks per worker a sweep is cut into at least, so that the last tasks do not leave workers
# idle (the slowest configurations cost about 20 times the fastest).
TASKS_PER_WORKER = 8
# Largest batch: about a second of work for the slowest (damped) configurations.
MAX_BATCH = 256
# How long to wait for a scheduler given by its address, s.
CONNECT_TIMEOUT = 10.0
# The LocalCluster's interface: loopback only.
LOOPBACK = '127.0.0.1'


class ClusterError(ValueError):
    """The cluster could not be reached or started (the message says which and why)."""


# Local worker processes a study may ask for.
MAX_WORKERS = 256


def add_arguments(parser: Any) -> None:
    """The options of every study tool for where it runs: ``--scheduler`` and ``--workers``."""
    from beck_monitor.tools import cli

    parser.add_argument(
        '--scheduler',
        type=cli.argument(lambda value: check_scheduler(str(value))),
        default=None,
        metavar='ADDRESS',
        help='a running dask scheduler (default: a local cluster on 127.0.0.1)',
    )
    parser.add_argument(
        '--workers',
        type=cli.argument(lambda value: cli.integer(value, '--workers', 1, MAX_WORKERS)),
        default=None,
        help='local worker processes (default: every core; 1 runs here, without a cluster)',
    )


def check_scheduler(text: str) -> str:
    """A scheduler address as dask takes it (``tcp://host:port``, ``host:port``), checked for
    shape only (ValueError naming it); reaching it is ``open_cluster``'s."""
    address = text.strip()
    if not address:
        raise ValueError('--scheduler must be an address such as tcp://127.0.0.1:8786, got ""')
    body = address.split('://', 1)[1] if '://' in address else address
    host, _, port = body.rpartition(':')
    if (
        not host
        or not port.isdigit()
        or not 0 < int(port) < 65536
        or any(c.isspace() for c in body)
    ):
        raise ValueError(
            f'--scheduler must be an address such as tcp://127.0.0.1:8786, got {address!r}'
        )
    return address if '://' in address else f'tcp://{address}'


@contextmanager
def open_cluster(scheduler: str | None = None, workers: int | None = None) -> Iterator[Client]:
    """A dask client on the scheduler at ``scheduler``, or on a new local cluster.

    Parameters
    ----------
    scheduler : str or None
        Address of a running scheduler (see ``check_scheduler``); None starts a LocalCluster.
    workers : int or None
        Worker processes of the LocalCluster (None: one per core); ignored with a scheduler.

    Yields
    ------
    distributed.Client
        Closed, with the LocalCluster and its processes, when the block ends.

    Raises
    ------
    ClusterError
        When the scheduler cannot be reached within ``CONNECT_TIMEOUT`` or the local cluster
        cannot start.
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as error:
            raise ClusterError(f'cannot reach the scheduler at {scheduler}: {error}') from None
        try:
            yield client
        finally:
            client.close()
        return
    count = (os.cpu_count() or 1) if workers is None else workers
    # The workers' spill and lock files: a directory of this study's, removed with it (dask's
    # default, a shared dask-scratch-space in the temporary directory, stays behind).
    scratch = tempfile.TemporaryDirectory(prefix='beck_monitor_dask_', ignore_cleanup_errors=True)
    try:
        cluster = LocalCluster(
            host=LOOPBACK,
            n_workers=count,
            threads_per_worker=1,
            processes=True,
            # The scheduler serves HTTP (health, metrics; the dashboard where bokeh is
            # installed) whatever this says: on a free loopback port, so that two studies
            # at once do not both ask for 8787.
            dashboard_address=f'{LOOPBACK}:0',
            silence_logs=logging.ERROR,
            env={'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1'},
            local_directory=scratch.name,
            scheduler_kwargs={'local_directory': scratch.name},
        )
    except (OSError, TimeoutError, RuntimeError) as error:
        scratch.cleanup()
        raise ClusterError(f'cannot start a local cluster of {count} workers: {error}') from None
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        try:
            cluster.close()
        finally:
            scratch.cleanup()


def worker_count(client: Client) -> int:
    """Workers the scheduler has now (at least 1: tasks wait for one to join)."""
    return max(1, len(client.scheduler_info(n_workers=-1)['workers']))


def batch_size(total: int, workers: int, requested: int | None = None) -> int:
    """Configurations per task: ``requested``, else about ``total / (TASKS_PER_WORKER x
    workers)``, at most ``MAX_BATCH`` and at least 1."""
    if requested is not None:
        return requested
    return max(1, min(MAX_BATCH, math.ceil(total / (TASKS_PER_WORKER * max(1, workers)))))


@dataclass(frozen=True)
class BatchTask:
    """A function of one batch, run with BLAS on one thread (picklable: sent to workers)."""

    function: Callable[[Any], Any]

    def __call__(self, batch: Any) -> Any:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api='blas'):
            return self.function(batch)


def progress_bar(total: int, label: str, stream: TextIO | None = sys.stderr, delay: float = 0.5):
    """A tqdm bar on ``stream`` that appears only once a run has lasted ``delay`` s."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=label,
        file=stream,
        delay=delay,
        disable=stream is None,
        leave=False,
        unit='run',
        dynamic_ncols=True,
    )


def map_batches(
    client: Client | None,
    function: Callable[[Any], Any],
    batches: Iterable[tuple[int, Any]],
    *,
    sizes: Callable[[Any], int] = len,
    total: int | None = None,
    label: str = 'configurations',
    progress: TextIO | None = None,
    on_result: Callable[[int, Any], None] | None = None,
) -> Iterator[tuple[int, Any]]:
    """``(number, function(batch))`` for every ``(number, batch)``, in the order they complete.

    Parameters
    ----------
    client : distributed.Client or None
        Where to run; None runs every batch here, in order (one worker, no cluster).
    function : callable
        Picklable function of one batch (a module-level function or a frozen dataclass).
    batches : iterable of (int, batch)
        Read lazily: at most ``IN_FLIGHT_PER_WORKER`` tasks per worker are submitted at once.
    sizes : callable
        Configurations in a batch, for the progress bar.
    total : int or None
        Configurations in all, for the progress bar.
    label : str
        The progress bar's label.
    progress : file or None
        Where to draw the progress bar; None for none.
    on_result : callable or None
        Called with ``(number, result)`` before the pair is yielded (tests stop a worker here).

    Raises whatever ``function`` raised on a batch, and ``distributed.KilledWorker`` when the
    workers running one batch died ``allowed-failures`` times.
    """
    task = BatchTask(function)
    with progress_bar(total or 0, label, progress) as bar:
        if client is None:
            for number, batch in batches:
                result = task(batch)
                bar.update(sizes(batch))
                if on_result is not None:
                    on_result(number, result)
                yield number, result
            return
        from distributed import as_completed

        pending = iter(batches)
        limit = IN_FLIGHT_PER_WORKER * worker_count(client)
        meta: dict[str, tuple[int, int]] = {}

        def submit() -> Any | None:
            item = next(pending, None)
            if item is None:
                return None
            number, batch = item
            future = client.submit(task, batch, pure=False)
            meta[future.key] = (number, sizes(batch))
            return future

        first = [f for f in (submit() for _ in range(limit)) if f is not None]
        if not first:
            return
        running = as_completed(first)
        for future in running:
            number, size = meta.pop(future.key)
            result = future.result()
            future.release()
            following = submit()
            if following is not None:
                running.add(following)
            bar.update(size)
            if on_result is not None:
                on_result(number, result)
            yield number, result


def chunks(items: Iterable[Any], size: int) -> Iterator[tuple[int, list[Any]]]:
    """``(number, list)`` of consecutive ``size`` items at a time (the last may be shorter)."""
    batch: list[Any] = []
    number = 0
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield number, batch
            number += 1
            batch = []
    if batch:
        yield number, batch

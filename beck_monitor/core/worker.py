"""Engine jobs off the caller's thread: a worker thread, and by default a process behind it.

The engine's eigenvalue calls go through scipy's LAPACK wrappers, which keep the GIL for the
whole call, and its Python bookkeeping keeps it too; a long window search on a thread of the
node's own process would therefore delay the thread that answers thrust by tens of
milliseconds at a time. So each ``EngineWorker`` owns a thread that hands its jobs to a child
process (multiprocessing's forkserver context, which forks from a clean server instead of the
running node) and waits for the answer with the GIL released. Jobs and results travel pickled;
a job never needs ROS.

Faults and supersession. A child that dies in the middle of a job (killed, out of memory) ends
the wait for its answer at once: the job comes back as a ``WorkerLost``, which the core retries
(``monitor.RETRY_DELAYS``), and the next job starts a fresh child. A job for a configuration
that is no longer current (``abandon``) is killed once it has run ``ABANDON_AFTER``: superseded
work never holds the worker for longer, while a short job (a damped reduced rebuild under a
streaming payload) ends on its own and keeps its child, whose bare-beam modes a new child would
compute again.

Signals. Ctrl-C, or a SIGTERM to the process group, reaches every process of the group; the
node decides when to stop. So the executable starts the forkserver while both are blocked,
and the forkserver ignores them from its first import (``beck_monitor.core.quiet``), so its
children are born ignoring them (``beck_monitor.core.forkserver``). ``stop`` kills the engine
process. An engine process also dies with
the forkserver, which ends when the node does.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import multiprocessing
import multiprocessing.connection
import signal
import threading
import time
from typing import Any

from threadpoolctl import threadpool_limits

from beck_monitor.core import forkserver
from beck_monitor.core.monitor import Job, job_name, WorkerLost

# s: a superseded job is killed once it has run this long. Killing costs a new child, which
# computes again the bare-beam modes of its element count: a job that ends sooner is cheaper
# left to end.
ABANDON_AFTER = 0.25
# s: before the child says it has started the job's own work (after Job.prepare, a fresh
# child's bare-beam modes), it is given this much more; a child that never says so (stopped,
# hung) is killed all the same.
PREPARE_GRACE = 2.0
POLL = 0.02  # s, how often the thread looks whether its job was superseded


def _die_with_parent() -> None:
    """Ask Linux for SIGKILL when the parent (the forkserver) ends; elsewhere a no-op."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _serve(
    connection: multiprocessing.connection.Connection, prepare: Callable[[], Any] | None
) -> None:
    """The child process: ``prepare``, then run each job received, send its result back."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    # Background work already (``core.background``, from the forkserver); and one BLAS
    # thread, so that a child takes at most one core.
    threadpool_limits(limits=1, user_api='blas')
    if prepare is not None:
        try:
            prepare()
        except Exception:  # noqa: B902 - a job meets it again and reports it
            pass
    while True:
        try:
            job = connection.recv()
            # Once per element count and process, and not the job's own time: the parent
            # counts ABANDON_AFTER from the marker (PREPARE_GRACE more before it).
            job.prepare()
            connection.send(_STARTED)
            connection.send(job.run())
        except (EOFError, OSError):  # the parent is gone
            return


class _Started:
    """What the child sends as it starts a job's own work (after ``Job.prepare``)."""


_STARTED = _Started()


def _superseded(job: Job) -> WorkerLost:
    return WorkerLost(f'the {job_name(job.kind)} was abandoned: its configuration changed')


class EngineWorker:
    """Runs ``Job``s in order on one thread (and its child process), newest of each kind.

    Parameters
    ----------
    name : str
        Name of the thread and the child process.
    done : callable
        Called on the worker thread with (job, result) after each job; the result is the
        job's value or a Failure.
    process : bool
        Run the jobs in a child process (default); False runs them on the thread itself,
        for tests that patch the engine in this process.
    prepare : callable, optional
        Picklable; with it, each child is started at once (the first as the worker starts,
        the next as the one before ends) and calls it before its first job, so that a job
        never waits for a child's start or what ``prepare`` computes (the bare beam's
        modes of the node's element count, ``Job.prepare``).
    """

    def __init__(
        self,
        name: str,
        done: Callable[[Job, Any], None],
        process: bool = True,
        prepare: Callable[[], Any] | None = None,
    ) -> None:
        self._name = name
        self._done = done
        self._process_wanted = process
        self._prepare = prepare
        self._process: Any = None
        self._connection: multiprocessing.connection.Connection | None = None
        self._pending: dict[str, Job] = {}
        self._current: Job | None = None  # the job the child works on
        self._doomed: Any = None  # the child ``abandon`` killed
        # Monotonic time the current job was sent to the child, then the time the child
        # started its own work (``_prepared``); inf before it is sent.
        self._started = math.inf
        self._prepared = False
        self._floor = 0  # jobs of older generations are abandoned
        self._wake = threading.Condition()
        self._stopped = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Job) -> None:
        """Queue ``job``; it replaces a job of the same kind that has not started yet."""
        with self._wake:
            self._pending.pop(job.kind, None)
            self._pending[job.kind] = job
            self._wake.notify()

    def abandon(self, generation: int) -> None:
        """Give up the jobs of configurations older than ``generation``: drop those queued
        (each answered as superseded, a ``WorkerLost``); one the child works on is killed
        once it has run ``ABANDON_AFTER`` (a job run on the thread itself cannot be stopped:
        it finishes and the core discards its result)."""
        dropped = []
        with self._wake:
            self._floor = max(self._floor, generation)
            for kind, job in list(self._pending.items()):
                if job.generation < generation:
                    dropped.append(self._pending.pop(kind))
            self._kill_if_superseded()
        # Each job gets an answer, so that the core knows it is no longer out (an
        # identification waits for its own before the next is due).
        for job in dropped:
            self._done(job, _superseded(job))

    def _kill_if_superseded(self) -> None:
        # Called with self._wake held.
        job, process = self._current, self._process
        if (
            job is not None
            and job.generation < self._floor
            and process is not None
            and process is not self._doomed
            and time.monotonic() - self._started
            >= ABANDON_AFTER + (0.0 if self._prepared else PREPARE_GRACE)
        ):
            self._doomed = process
            process.kill()

    def stop(self) -> None:
        """End the thread and terminate the child, even in the middle of a job."""
        with self._wake:
            self._stopped = True
            self._wake.notify()
            process = self._process
        if process is not None and process.is_alive():
            process.kill()  # nothing of a job's to clean up; it works on a stopped child too

    def _start_process(self) -> None:
        context = forkserver.context()
        ours, theirs = context.Pipe()
        process = context.Process(
            target=_serve, args=(theirs, self._prepare), name=self._name, daemon=True
        )
        process.start()
        theirs.close()
        with self._wake:
            self._process, self._connection = process, ours
            if self._stopped:  # stopped while the process started: it gets no job
                process.kill()
                raise RuntimeError('the worker was stopped')

    def _run(self, job: Job) -> Any:
        if not self._process_wanted:
            return job.run()
        try:
            self._live_process()
            with self._wake:
                if job.generation < self._floor:
                    return _superseded(job)
                connection = self._connection
                self._started = time.monotonic()
            connection.send(job)
            while True:
                if connection.poll(POLL):
                    message = connection.recv()
                    if not isinstance(message, _Started):
                        return message
                    with self._wake:
                        self._started, self._prepared = time.monotonic(), True
                with self._wake:
                    self._kill_if_superseded()
        except Exception as error:  # noqa: B902 - the thread must keep serving
            # The child died (killed, out of memory) or could not start: the next job starts
            # a new one, and the dead one's pipe and process entry go with it.
            return WorkerLost(
                f'the engine process of the {job_name(job.kind)} died '
                f'({self._discard_process() or type(error).__name__})'
            )

    def _discard_process(self) -> str | None:
        """End the child and drop its pipe; return how it ended, if it has ('killed by
        SIGKILL', 'exit code 1')."""
        with self._wake:
            process, connection = self._process, self._connection
            self._process = self._connection = None
        if connection is not None:
            connection.close()
        if process is None:
            return None
        process.join(timeout=0.5)  # a dead child's pipe closes as it exits
        if process.is_alive():
            process.kill()
            process.join(timeout=1.0)
        code = process.exitcode
        if code is None:
            return None
        if code < 0:
            try:
                return f'killed by {signal.Signals(-code).name}'
            except ValueError:
                return f'killed by signal {-code}'
        return f'exit code {code}'

    def _live_process(self) -> None:
        """Start a child unless one is alive and not doomed; raises if it cannot."""
        with self._wake:
            process, doomed = self._process, self._doomed
        if process is None or process is doomed or not process.is_alive():
            self._discard_process()
            self._start_process()

    def _ready_process(self) -> None:
        """Start a child now, if jobs are to find one prepared (``prepare``) and none is."""
        if self._prepare is None or not self._process_wanted:
            return
        try:
            self._live_process()
        except Exception:  # noqa: B902 - the next job starts one again and reports why
            pass

    def _loop(self) -> None:
        while True:
            self._ready_process()
            with self._wake:
                while not self._pending and not self._stopped:
                    self._wake.wait()
                if self._stopped:
                    return
                kind = next(iter(self._pending))
                job = self._current = self._pending.pop(kind)
                self._started, self._prepared = math.inf, False  # not sent yet
            try:
                result = self._run(job)
            finally:
                with self._wake:
                    self._current = None
            with self._wake:
                if self._stopped:
                    return
            self._done(job, result)

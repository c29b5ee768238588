"""Execution backends: run a function over tasks and yield results as they finish.

Every backend has ``map_unordered(fn, tasks)`` yielding ``(task, result, error)``
with exactly one of ``result`` / ``error`` set, in completion order. The runner
records each result as it arrives, so the order never reaches the tables.

* :class:`SerialBackend` runs in the calling process (``--workers 1``).
* :class:`ProcessBackend` runs a :class:`concurrent.futures.ProcessPoolExecutor`
  (forkserver start where available, so workers do not inherit the caller's threads).
* :class:`DaskBackend` submits one task per point to a Dask distributed scheduler
  (``--scheduler ADDRESS``, or an existing ``distributed.Client``).
"""

import multiprocessing
import os
import signal
import threading
import time
import uuid
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager

from .._interrupt import stop_pool
from .._io import process_alive


class SerialBackend:
    """Run tasks one after another in this process."""

    name = "serial"
    workers = 1

    def map_unordered(self, fn, tasks):
        """Yield ``fn(task)`` for every task, in completion order.

        Parameters
        ----------
        fn : callable
            ``fn(task)`` returns the task's result (:func:`schedopt.study.point.run_task`).
        tasks : iterable of dict
            The tasks (:meth:`schedopt.study.spec.Study.task`).

        Yields
        ------
        task : dict
            The task that finished.
        result : object or None
            ``fn(task)``; None when it raised.
        error : Exception or None
            What ``fn(task)`` raised; None on success.
        """
        for task in tasks:
            try:
                yield task, fn(task), None
            except Exception as e:
                yield task, None, e

    def close(self, abort=False):
        """Release the backend; ``abort`` drops work not yet started.

        Parameters
        ----------
        abort : bool
            Accepted for the common interface; tasks run only inside
            :meth:`map_unordered`, so there is nothing left to drop.
        """
        pass


def _watch_main(pid):
    # A worker whose study process was killed (SIGKILL leaves no chance to shut the
    # pool down) would otherwise finish its task and wait forever on the call queue.
    # The workers are children of the forkserver, which lives as long as they do, so
    # the study process itself is watched.
    while True:
        if not process_alive(pid):
            os._exit(1)
        time.sleep(0.5)


def _worker_init(main_pid):
    # Ctrl-C reaches the whole process group; the study process alone handles it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_main, args=(main_pid,), daemon=True).start()


#: Imported once by the fork server, so that every worker starts with them loaded
#: (importing the designer's solvers takes seconds).
_PRELOAD = ["schedopt.study.point", "schedopt.design", "schedopt.metrics", "schedopt.sim"]


#: Thread-pool sizes of the numerical libraries in worker processes: the pool is the
#: parallelism, and the study's matrices are small (12 x 12), for which multi-threaded
#: BLAS is several times slower than one thread. Values the user set are kept.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def _worker_env():
    """Environment of processes started inside the block (libraries read it on import)."""
    added = [k for k in _THREAD_VARS if k not in os.environ]
    for k in added:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _context():
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    from multiprocessing import forkserver
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(_PRELOAD)  # no effect once the fork server runs
    with _worker_env():
        forkserver.ensure_running()  # workers fork from it and inherit its environment
    return ctx


class ProcessBackend:
    """Run tasks in a pool of local worker processes.

    Parameters
    ----------
    workers : int
        Number of processes.
    """

    name = "process"

    def __init__(self, workers):
        self.workers = int(workers)
        self._ctx = _context()
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx,
                                         initializer=_worker_init, initargs=(os.getpid(),))

    def map_unordered(self, fn, tasks):
        """Yield ``fn(task)`` for every task, in completion order.

        Parameters
        ----------
        fn : callable
            ``fn(task)`` returns the task's result (:func:`schedopt.study.point.run_task`).
        tasks : iterable of dict
            The tasks (:meth:`schedopt.study.spec.Study.task`); all are submitted to
            the pool at once.

        Yields
        ------
        task : dict
            The task that finished.
        result : object or None
            ``fn(task)``; None when it raised.
        error : Exception or None
            What ``fn(task)`` raised, or the pool error of a worker that died; None
            on success.
        """
        with _worker_env():  # spawned workers (no fork server) start here
            futures = {self._pool.submit(fn, t): t for t in tasks}
        try:
            for fut in as_completed(futures):
                task = futures.pop(fut)
                try:
                    yield task, fut.result(), None
                except Exception as e:  # a worker that died (BrokenProcessPool) or raised
                    yield task, None, e
        finally:
            for fut in futures:
                fut.cancel()

    def close(self, abort=False):
        """Shut the pool down; ``abort`` ends running tasks instead of waiting for them.

        Parameters
        ----------
        abort : bool
            True: stop the worker processes now (running tasks are lost); False: wait
            for running tasks and cancel the queued ones.
        """
        if abort:
            # Running points are lost anyway (they are not recorded); end them now
            # rather than at interpreter exit, which would wait for them.
            stop_pool(self._pool)
            return
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """Run tasks on a Dask distributed cluster.

    Parameters
    ----------
    scheduler : str, optional
        Scheduler address, e.g. ``tcp://10.0.0.5:8786``.
    client : distributed.Client, optional
        An existing client (not closed by :meth:`close`).
    timeout : str or float
        How long to try to connect to ``scheduler`` [s] as a number, or a Dask time string
        (e.g. ``"30s"``).

    Notes
    -----
    The workers need schedopt (and its dependencies) importable; they receive the
    complete problem data of every point, not file names. Designs in threads of one
    worker process take turns (the NLP solver is not thread-safe), so start workers
    with one thread each and one process per core (``dask worker ADDRESS --nworkers N
    --nthreads 1``), best with ``OPENBLAS_NUM_THREADS=1``.
    """

    name = "dask"

    def __init__(self, scheduler=None, client=None, timeout="30s"):
        try:
            import distributed
        except ImportError:  # pragma: no cover - depends on the installation
            from ..problem import ProblemError
            raise ProblemError("command line", "--scheduler", "Dask distributed is not installed",
                               "pip install 'schedopt[study]'") from None
        self._distributed = distributed
        self._own = client is None
        if client is None:
            try:
                client = distributed.Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError, ValueError) as e:
                from ..problem import ProblemError
                raise ProblemError("command line", "--scheduler", f"cannot connect to {scheduler!r} ({e})",
                                   "the address of a running Dask scheduler, e.g. tcp://host:8786") from None
        self.client = client
        self.workers = len(self.client.scheduler_info().get("workers", {}))

    def map_unordered(self, fn, tasks):
        """Yield ``fn(task)`` for every task, in completion order.

        Parameters
        ----------
        fn : callable
            ``fn(task)`` returns the task's result (:func:`schedopt.study.point.run_task`).
        tasks : iterable of dict
            The tasks (:meth:`schedopt.study.spec.Study.task`), each with its ``id``,
            used in the Dask task key.

        Yields
        ------
        task : dict
            The task that finished.
        result : object or None
            ``fn(task)``; None when it raised.
        error : Exception or None
            What ``fn(task)`` raised, or the error of a lost worker; None on success.
        """
        tag = uuid.uuid4().hex[:8]
        futures = {}
        for t in tasks:
            fut = self.client.submit(fn, t, key=f"schedopt-point-{t['id']}-{tag}", pure=False)
            futures[fut.key] = (fut, t)
        try:
            for fut in self._distributed.as_completed([f for f, _ in futures.values()]):
                _, task = futures.pop(fut.key)
                try:
                    yield task, fut.result(), None
                except Exception as e:  # a task that raised or a worker that was lost
                    yield task, None, e
                fut.release()
        finally:
            if futures:
                self.client.cancel([f for f, _ in futures.values()])

    def close(self, abort=False):
        """Release the backend; ``abort`` drops work not yet started.

        Parameters
        ----------
        abort : bool
            Accepted for the common interface and not used here: the queued tasks are
            cancelled when the :meth:`map_unordered` generator is closed. A client the
            backend created is closed; one passed in is left open.
        """
        if self._own:
            self.client.close()


def make_backend(workers=None, scheduler=None, client=None, pending=None):
    """The backend for the given options.

    Parameters
    ----------
    workers : int, optional
        Local processes (default ``os.cpu_count()``); 1 runs in this process.
    scheduler : str, optional
        Dask scheduler address; selects the Dask backend.
    client : distributed.Client, optional
        Existing Dask client; selects the Dask backend.
    pending : int, optional
        Number of tasks; no more processes than tasks are started.

    Returns
    -------
    SerialBackend, ProcessBackend or DaskBackend
        Serial when ``pending`` is 0 or at most one process would run; Dask when
        ``scheduler`` or ``client`` is given; otherwise a pool of
        ``min(workers, pending)`` processes.

    Raises
    ------
    schedopt.problem.ProblemError
        Dask distributed is not installed, or the scheduler cannot be reached.
    """
    if pending == 0:
        return SerialBackend()  # nothing to compute: no pool, no cluster connection
    if scheduler is not None or client is not None:
        return DaskBackend(scheduler, client)
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if pending is not None:
        n = min(n, max(pending, 1))
    if n <= 1:
        return SerialBackend()
    return ProcessBackend(n)

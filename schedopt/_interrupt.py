"""Interrupts that stop a command, whatever library is running.

Ctrl-C (SIGINT) and SIGTERM must end a long command within about two seconds and
never let a search finish as if nothing happened. Python raises
:class:`KeyboardInterrupt` in the main thread, but a library may catch it: CasADi
turns an interrupt during an IPOPT solve into the return status
``NonIpopt_Exception_Thrown`` and carries on. :func:`handling` therefore records the
signal before raising, and long loops call :func:`check` after every library call
that may have swallowed it (every IPOPT solve, every Monte Carlo chunk).
"""

import signal
import sys
import threading
from contextlib import contextmanager


class Interrupted(KeyboardInterrupt):
    """The command was interrupted by a signal.

    Attributes
    ----------
    signum : int
        The signal (``signal.SIGINT`` or ``signal.SIGTERM``).
    """

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_status(self):
        """Shell convention ``128 + signal``: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


_received = None


def received():
    """The signal number received inside :func:`handling`, or None."""
    return _received


def active():
    """Whether this thread runs inside :func:`handling` (its handlers are in force).

    Returns
    -------
    bool
    """
    return threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is _handler


def check():
    """Raise :class:`Interrupted` if a signal arrived (a library may have swallowed it)."""
    if _received is not None:
        raise Interrupted(_received)


def _handler(signum, frame):
    global _received
    _received = signum
    raise Interrupted(signum)


def _unraisable(hook):
    """A :data:`sys.unraisablehook` that keeps an interrupt raised in a C callback quiet.

    A signal that arrives while Python code runs as a callback from C (llvmlite's
    object cache while numba compiles, a ctypes callback) raises :class:`Interrupted`
    where it cannot propagate; Python would print it as an ignored exception with its
    traceback. The signal is already recorded, so the next :func:`check` raises it;
    every other unraisable exception goes to ``hook``.
    """

    def quiet(unraisable):
        if isinstance(unraisable.exc_value, Interrupted):
            return
        hook(unraisable)

    return quiet


@contextmanager
def handling(signals=(signal.SIGINT, signal.SIGTERM)):
    """Turn SIGINT and SIGTERM into :class:`Interrupted` inside the block.

    Only the main thread can own signal handlers; elsewhere the block runs unchanged.
    The previous handlers are restored on exit and the recorded signal is cleared.
    """
    global _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _handler) for s in signals}
    old_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(old_hook)
    _received = None
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sys.unraisablehook = old_hook
        _received = None


def stop_pool(pool, timeout=2.0):
    """End a :class:`concurrent.futures.ProcessPoolExecutor` now: its work is lost anyway.

    The workers are terminated, waited for (killed if they outlive ``timeout`` seconds),
    and only then is the pool shut down: a pool shut down without waiting keeps its
    management thread, which the interpreter joins at exit, so the process could hang
    after it has reported the interrupt.

    Parameters
    ----------
    pool : ProcessPoolExecutor
    timeout : float
        Seconds a terminated worker may take to end [s].
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout)
        if proc.is_alive():
            proc.kill()
            proc.join(timeout)
    pool.shutdown(wait=True, cancel_futures=True)

"""First compilation of the numba kernels, out of the way of interrupts.

numba compiles a kernel on its first call in a fresh environment (some seconds; the
covariance loop of :mod:`schedopt.kalman` takes about 10 s on a 2-core machine) and
loads it from its on-disk cache afterwards (under a second). A signal that arrives
while the compiler runs may land in a callback from LLVM, where the exception its
handler raises cannot propagate (:func:`schedopt._interrupt._unraisable`); the command
would only stop once the compilation is over, many seconds later.

So while a command owns the interrupt handlers (:func:`schedopt._interrupt.active`)
and a kernel's cache is cold, :func:`prepare` compiles it in a child process, which
writes numba's cache, and waits for the child in plain Python: an interrupt stops the
command at once and the child with it. The command then loads the kernel from the
cache. Where the cache cannot be written or read (a read-only installation without a
user cache folder, a numba whose cache internals differ), the kernel is compiled in
the process as before, so nothing depends on this for correctness.
"""

import importlib
import subprocess
import sys
import time
from pathlib import Path

from . import _interrupt

#: The kernels: name -> (module, function returning the numba dispatcher, warm-up function name).
KERNELS = {
    "riccati": ("schedopt.kalman", "_compiled_loop", "warm"),
    "products": ("schedopt.kalman", "_compiled_products", "warm_products"),
    "simulator": ("schedopt.sim._compiled", "dispatcher", "warm"),
}

#: Seconds between two looks at the compiling child (the delay an interrupt can take).
POLL_S = 0.05

#: Kernels found compiled (or plain Python) in this process: a compiled kernel stays so,
#: and asking numba for its signatures costs more than the short calls it precedes.
_READY = set()


def _parts(name):
    module, dispatcher, warm = KERNELS[name]
    mod = importlib.import_module(module)
    return getattr(mod, dispatcher)(), getattr(mod, warm)


def cached(dispatcher):
    """Whether numba's on-disk cache holds a compiled version of ``dispatcher``.

    Parameters
    ----------
    dispatcher : numba dispatcher
        A function compiled with ``cache=True``.

    Returns
    -------
    bool or None
        True or False from the cache index (which numba discards when the source
        changed); None where the dispatcher keeps no cache numba lets us read.
    """
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:                   # numba internals differ: nothing to tell
        return None


def _compile_in_child(names):
    """Compile ``names`` in a child process; stop it if this one is interrupted.

    Returns
    -------
    bool
        Whether the child ended normally.
    """
    root = str(Path(__file__).resolve().parent.parent)
    code = ("import sys; root = sys.argv[1]; sys.path.insert(0, root) if root not in sys.path else None; "
            "from schedopt._jit import warm_here; warm_here(sys.argv[2:])")
    try:
        proc = subprocess.Popen([sys.executable, "-c", code, root, *names], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:                     # no interpreter to start (an embedded Python)
        return False
    try:
        while proc.poll() is None:
            time.sleep(POLL_S)          # a signal handler raises here, in plain Python
            _interrupt.check()
        _interrupt.check()              # a Ctrl-C that also ended the child
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode == 0


def warm_here(names):
    """Compile (or load) the kernels ``names`` in this process.

    Parameters
    ----------
    names : iterable of str
        Keys of :data:`KERNELS`.
    """
    for name in names:
        _parts(name)[1]()


def prepare(name):
    """Make kernel ``name`` ready to run without compiling where an interrupt waits.

    Callers call it before every use. It does nothing once the kernel is compiled in
    this process, or where the kernel is a plain function (no numba, or
    ``NUMBA_DISABLE_JIT``). Otherwise, under :func:`schedopt._interrupt.handling` with a
    cold cache, it compiles the kernel in a child process first (see the module notes);
    then it loads the kernel here, from the cache (or compiles it here where there is
    no usable cache).

    Parameters
    ----------
    name : str
        A key of :data:`KERNELS`.
    """
    if name in _READY:
        return
    dispatcher, warm = _parts(name)       # warm calls the dispatcher itself, never prepare
    if not getattr(dispatcher, "signatures", True):   # neither compiled already nor plain Python
        if _interrupt.active() and cached(dispatcher) is False:
            _compile_in_child([name])
        warm()
    _READY.add(name)

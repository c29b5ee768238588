"""The multi-start of a design over its axis sequences in two processes (POSIX ``fork``).

The multi-start screens every axis sequence with a programme of its own, then refines
the sequences whose screening came near the best of all; the sequences do not depend on
each other otherwise. A forked child screens part of them while this process screens the
rest; this process then tells the child which of its sequences to refine, and both
refine their own. The child starts from this process's state (the problem, the starting
points, the Riccati model) and runs the same code on the same data in the same order per
sequence, so the runs are those of a design in one process bit for bit; only their wall
times differ. The child's programmes stay in the child: a later stage that needs one
builds it here (:class:`schedopt.design.designer.Programmes`).

Forking is used where it is safe and pays: Linux, at least two CPUs for this process, no
other thread in it (a thread may hold a lock the child would inherit locked), not inside
a worker process of its own (a study's workers are the parallelism there), and at least
two sequences. A child that ends without its result is not an error: this process then
does the child's part itself. An exception the child raised is raised here.

Interrupts: the child ignores SIGINT (Ctrl-C reaches the whole process group) and ends
on SIGTERM; this process handles both, and ends the child before the interrupt goes on.
"""

import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time

#: Whether a design may screen its axis sequences in a forked child (tests compare the
#: two ways by turning it off).
ENABLED = True


def available(n_sequences):
    """Whether a design with ``n_sequences`` axis sequences screens them in two processes.

    Parameters
    ----------
    n_sequences : int
        Number of axis sequences of the design.

    Returns
    -------
    bool
    """
    if not ENABLED or n_sequences < 2 or not sys.platform.startswith("linux") or not hasattr(os, "fork"):
        return False
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return cpus >= 2 and threading.active_count() == 1 and multiprocessing.parent_process() is None


def split(plan):
    """Plan entries for this process and for the child, balanced by their numbers of starts.

    Parameters
    ----------
    plan : list of (axes, starts)
        The multi-start plan, in order.

    Returns
    -------
    mine, theirs : list of int
        Indices into ``plan``; the first entry is this process's.
    """
    mine, theirs = [], []
    load = [0, 0]
    for i, (_, starts) in enumerate(plan):
        side = 0 if load[0] <= load[1] else 1
        (mine if side == 0 else theirs).append(i)
        load[side] += len(starts)
    return mine, theirs


def _send(fd, obj):
    """Write ``obj`` to ``fd`` as an 8-byte length and its pickle."""
    payload = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(len(payload).to_bytes(8, "little") + payload)
    while view:
        view = view[os.write(fd, view):]


def _recv(fd):
    """The next object :func:`_send` wrote to ``fd``; None where the writer ended first."""
    def exactly(n):
        chunks, got = [], 0
        while got < n:
            b = os.read(fd, min(n - got, 1 << 20))
            if not b:
                return None
            chunks.append(b)
            got += len(b)
        return b"".join(chunks)
    head = exactly(8)
    body = None if head is None else exactly(int.from_bytes(head, "little"))
    if body is None:
        return None
    try:
        return pickle.loads(body)
    except Exception:                   # a result that cannot be read: as if there were none
        return None


def _kept(local, kept):
    ids = {id(s) for s in kept}
    return [k for k, s in enumerate(local) if id(s) in ids]


def _child(plan, part, nlps, screen_one, refine_one, fd_in, fd_out):
    """The child's whole life: screen ``part``, refine the entries the parent selects, exit."""
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        t0 = time.perf_counter()
        kept, out = {}, []
        for i in part:
            seq, start_list = plan[i]
            local = []
            kept[i] = screen_one(nlps[seq], start_list, local, None)
            out.append((i, local, _kept(local, kept[i]), nlps[seq].build_s))
        _send(fd_out, ("screened", out))
        selected = _recv(fd_in)
        refined = []
        for i in selected or ():
            local = []
            refine_one(nlps[plan[i][0]], kept[i], local)
            refined.append((i, local))
        _send(fd_out, ("refined", refined, time.perf_counter() - t0))
        code = 0
    except BaseException as e:          # noqa: BLE001 - every failure goes back to the parent
        try:
            pickle.loads(pickle.dumps(e))   # what the parent must read back
        except Exception:               # an exception that does not survive pickling: its text
            e = RuntimeError(f"{type(e).__name__}: {e}")
        try:
            _send(fd_out, ("error", e))
        except OSError:                 # the parent is gone
            pass
    finally:
        os._exit(code)                  # never the parent's clean-up, buffers or atexit


def _message(msg, kind):
    """The payload of a child's message of ``kind``; raises the child's exception."""
    if msg is not None and msg[0] == "error":
        raise msg[1]
    return msg if msg is not None and msg[0] == kind else None


def multistart(plan, nlps, screen_one, select, refine_one, bar):
    """Screen and refine every plan entry, part of them in a forked child where :func:`available`.

    Without a child every entry is screened here, in plan order, then the selected ones
    are refined, in plan order; with one, each process does that for its own entries.

    Parameters
    ----------
    plan : list of (axes, starts)
        The multi-start plan.
    nlps : Programmes
        The programmes by axes, built on first use (here and, separately, in the child).
    screen_one : callable
        ``screen_one(programme, starts, runs, bar) -> screened``: the first stage for one
        sequence, appending its runs to ``runs``.
    select : callable
        ``select(plan, screened) -> axes``: the sequences to refine, from ``{axes:
        screened}`` of all.
    refine_one : callable
        ``refine_one(programme, screened, runs)``: the second stage for one sequence.
    bar : Progress or None
        Advanced by every screening run (the child's when they arrive).

    Returns
    -------
    screen_runs, refine_runs : dict
        ``{axes: [LocalSolution]}`` of the two stages (refine: the selected sequences).
    info : dict or None
        None without a child; else ``child_sequences`` (the axes the child screened),
        ``child_refined`` (those it refined), ``child_wall_s`` [s], ``child_build_s`` [s]
        (its programmes' construction) and ``fallback`` (True where the child ended
        without its result and this process did its part).
    """
    screened, screen_runs, refine_runs = {}, {}, {}

    def screen_here(i):
        seq, start_list = plan[i]
        screen_runs[seq] = []
        screened[seq] = screen_one(nlps[seq], start_list, screen_runs[seq], bar)

    def refine_here(seq):
        refine_runs[seq] = []
        refine_one(nlps[seq], screened[seq], refine_runs[seq])

    if not available(len(plan)):
        for i in range(len(plan)):
            screen_here(i)
        for seq in select(plan, screened):
            refine_here(seq)
        return screen_runs, refine_runs, None
    mine, theirs = split(plan)
    p2c_r, p2c_w = os.pipe()
    c2p_r, c2p_w = os.pipe()
    pid = os.fork()
    if pid == 0:                        # pragma: no cover - the child's exit ends its coverage
        os.close(p2c_w)
        os.close(c2p_r)
        _child(plan, theirs, nlps, screen_one, refine_one, p2c_r, c2p_w)
    info = {"child_sequences": [list(plan[i][0]) for i in theirs], "child_refined": [], "child_wall_s": 0.0,
            "child_build_s": 0.0, "fallback": False}
    try:                                # from the fork on: whatever happens, the child ends
        os.close(p2c_r)
        os.close(c2p_w)
        for i in mine:
            screen_here(i)
        first = _message(_recv(c2p_r), "screened")
        if first is None:
            info["fallback"] = True
            for i in theirs:
                screen_here(i)
        else:
            for i, local, kept, build_s in first[1]:
                seq = plan[i][0]
                screen_runs[seq], screened[seq] = local, [local[k] for k in kept]
                info["child_build_s"] += float(build_s)
                if bar is not None:
                    bar.update(len(local))
        chosen = set(select(plan, screened))
        alive = first is not None
        theirs_chosen = [i for i in theirs if plan[i][0] in chosen]
        if alive:
            try:
                _send(p2c_w, theirs_chosen)
            except OSError:             # the child is gone
                alive = False
                info["fallback"] = True
        for i, (seq, _) in enumerate(plan):
            if seq in chosen and (i in mine or not alive):
                refine_here(seq)
        second = _message(_recv(c2p_r), "refined") if alive else None
        if alive and second is None:
            info["fallback"] = True
            for i in theirs_chosen:
                refine_here(plan[i][0])
        elif second is not None:
            for i, local in second[1]:
                refine_runs[plan[i][0]] = local
            info["child_refined"] = [list(plan[i][0]) for i, _ in second[1]]
            info["child_wall_s"] = float(second[2])
        os.waitpid(pid, 0)
        pid = None
    finally:
        os.close(p2c_w)
        os.close(c2p_r)
        if pid is not None:             # an interrupt or an error here: the child's work is lost
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
    return screen_runs, refine_runs, info

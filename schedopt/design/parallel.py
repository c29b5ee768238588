"""The multi-start of a design, and other independent pieces of it, in two processes (POSIX ``fork``).

The multi-start screens the starts of every axis sequence with a programme of its own,
then runs the best capped screening points of the sequences whose screening came near
the best of all to convergence (:mod:`.designer`). A forked child shares the work, and
this process keeps every decision:

- With several axis sequences, the child screens part of the sequences while this
  process screens the rest; this process then tells the child which of its sequences
  to refine, and each refines its own (the child builds the programmes of its part).
- With one sequence, its programme is built here and its first :data:`HEAD` starts are
  screened here; then the child, which inherits both, screens the second half of the
  other starts while this process screens the first; this process then shares the
  points to refine between the two.

Other independent pieces of a design (the tie-break's heading programmes, each from its
own start) run one in this process and the rest in a child (:func:`both`); a piece that a
decision after this process's piece may drop (the refinement of a second candidate on the
analysis core) runs ahead in a child, which is ended where it is not wanted (:func:`ahead`).

A process that waits for the other (this one for the child's screening, the child for
this process's answer) makes meanwhile the core evaluations the ranking will ask for
(``idle``, :class:`schedopt.design.evaluation.Prefetch`), one at a time, looking before
each whether the other is ready; the child's come back with its refined runs.

A limited-memory screening run stops where it comes near a solution an earlier run
converged to. The child's half of the starts is screened with the solutions known at the
fork, not with those this process's half finds after it, so it stands only where this
process's half converged nowhere new (then every run of the child's half saw the
solutions a search in one process would have shown it); otherwise this process ends the
child and screens the second half itself. Either way the runs are those of a search in
one process, bit for bit; only their wall times differ.

Forking is used where it is safe and pays: Linux, at least two CPUs for this process, no
other thread in it (a thread may hold a lock the child would inherit locked), not inside
a worker process of its own (a study's workers are the parallelism there), and at least
two sequences or two starts. A child that cannot be forked or ends without its result is
not an error: this process then does the child's part itself. An exception the child
raised is raised here.

Interrupts: the child ignores SIGINT (Ctrl-C reaches the whole process group) and ends
on SIGTERM; this process handles both, and ends the child before the interrupt goes on.
A child that finished its work (or is not wanted) is reaped at the next fork or at exit,
not waited for where it tears down its copy of this process's memory.
"""

import atexit
import gc
import multiprocessing
import os
import pickle
import select
import signal
import sys
import threading
import time

#: Whether a design may screen its axis sequences in a forked child (tests compare the
#: two ways by turning it off).
ENABLED = True


def available(n_parts):
    """Whether a multi-start of ``n_parts`` parts (sequences or starts) uses two processes.

    Parameters
    ----------
    n_parts : int
        Number of axis sequences of the design, or of starts of its one sequence.

    Returns
    -------
    bool
    """
    if not ENABLED or n_parts < 2 or not sys.platform.startswith("linux") or not hasattr(os, "fork"):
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


def _ready(fd):
    """Whether ``fd`` has something to read (a message, or the writer's end) now."""
    try:
        return bool(select.select([fd], [], [], 0.0)[0])
    except (OSError, ValueError):
        return True


def _live(life, fd_in, fd_out):
    """The child's whole life: ``life(recv, send, ready)``, its exception sent back, then exit.

    ``ready()`` tells whether a message from the parent is waiting.
    """
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        life(lambda: _recv(fd_in), lambda obj: _send(fd_out, obj), lambda: _ready(fd_in))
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


class _Child:
    """A forked child living ``life(recv, send, ready)`` (:func:`_live`), as a context manager.

    Leaving the context ends the child: it is waited for where it finished its life,
    killed otherwise (an interrupt or an error here, or a result no longer wanted).
    """

    def __init__(self, life):
        _reap()
        p2c_r, p2c_w = os.pipe()
        c2p_r, c2p_w = os.pipe()
        # A collection in the child writes to every object it visits, copying the pages
        # it shares with this process: the child leaves the inherited objects alone.
        gc.freeze()
        try:
            pid = os.fork()
        except OSError:                 # no process to be had: this process does it all
            pid = None
        if pid == 0:                    # pragma: no cover - the child's exit ends its coverage
            gc.disable()
            os.close(p2c_w)
            os.close(c2p_r)
            _live(life, p2c_r, c2p_w)
        gc.unfreeze()
        os.close(p2c_r)
        os.close(c2p_w)
        self.pid, self._w, self._r = pid, p2c_w, c2p_r
        #: False once the child ended without a message asked for (or was ended, or
        #: could not be forked).
        self.alive = pid is not None
        self.finished = False
        if pid is None:
            os.close(p2c_w)
            os.close(c2p_r)

    def send(self, obj):
        """Send ``obj`` to the child -> whether it could be sent."""
        if self.alive:
            try:
                _send(self._w, obj)
            except OSError:             # the child is gone
                self.alive = False
        return self.alive

    def waiting(self):
        """Whether the child's next message (or its end) is here already, or there is no child."""
        return not self.alive or _ready(self._r)

    def recv(self, kind):
        """The child's next message of ``kind`` (a tuple), None where it ended without one.

        Raises the exception the child raised.
        """
        msg = _recv(self._r) if self.alive else None
        if msg is not None and msg[0] == "error":
            self.alive = False
            raise msg[1]
        if msg is None or msg[0] != kind:
            self.alive = False
            return None
        return msg

    def end(self, finished=False, now=True):
        """End the child: let it finish where ``finished`` (its life is over), else kill it.

        With ``now``, wait until it is gone; otherwise a child still tearing down its
        copy of this process's memory (about 6 ms for a design process) is reaped later
        (:func:`_reap`), off the design's path.
        """
        if self.pid is None:
            return
        os.close(self._w)
        os.close(self._r)
        try:
            if not finished:
                os.kill(self.pid, signal.SIGKILL)
            if now:
                os.waitpid(self.pid, 0)
            elif os.waitpid(self.pid, os.WNOHANG)[0] == 0:
                _ENDING.append(self.pid)
        except (ProcessLookupError, ChildProcessError):
            pass
        self.pid, self.alive = None, False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        # A child left after an error or an interrupt is waited for: nothing of the
        # command may outlive it. One that finished, or is not wanted, is reaped later.
        self.end(finished=exc[0] is None and self.finished, now=exc[0] is not None)
        return False


#: Children ended but not yet reaped (:meth:`_Child.end` with ``now=False``).
_ENDING = []


def _reap(block=False):
    """Reap the children of :data:`_ENDING` that are gone (all of them, waiting, with ``block``)."""
    for pid in list(_ENDING):
        try:
            if os.waitpid(pid, 0 if block else os.WNOHANG)[0] == 0:
                continue
        except ChildProcessError:
            pass
        _ENDING.remove(pid)


atexit.register(_reap, True)


#: Starts of a one-sequence design screened before the fork. The first starts are the
#: structured ones (equal spacing first), the likeliest to converge in the screening;
#: the child inherits what they found, so its half stands unless the starts screened
#: here after the fork converge somewhere new.
HEAD = 2


def _info(split_by):
    return {"split": split_by, "child_sequences": [], "child_starts": [], "child_refined": [],
            "child_wall_s": 0.0, "child_build_s": 0.0, "fallback": False, "idle_core_evaluations": 0,
            "child_core_evaluations": 0}


def _wait(child, idle, info):
    """While the child has not answered: ``idle``'s evaluations here (counted in ``info``)."""
    if idle is not None:
        info["idle_core_evaluations"] += idle.run(child.waiting)


def _child_idle(idle, ready):
    """In the child, while the parent has not answered: ``idle``'s evaluations, from the last."""
    if idle is not None:
        idle.run(ready, reverse=True)


def _made(idle):
    return idle.made() if idle is not None else []


def _merged(idle, entries, info):
    if idle is not None:
        info["child_core_evaluations"] += idle.merge(entries)


def multistart(plan, nlps, bar, *, screen, select, points, refine, idle=None):
    """Screen and refine every plan entry, sharing the work with a forked child where :func:`available`.

    The stages are those of a search in one process: every sequence screened, in plan
    order; the selected ones refined, in plan order, each from its points in order. Two
    processes give the same runs in the same order (see the module's description).

    Parameters
    ----------
    plan : list of (axes, starts)
        The multi-start plan.
    nlps : Programmes
        The programmes by axes, built on first use (here and, separately, in the child).
    bar : Progress or None
        Advanced by every screening run (the child's when they arrive).
    screen : callable
        ``screen(programme, starts, runs, bar, part=None, known=None) -> screened``: the
        first stage for one sequence (the starts ``part`` of it, the converged decision
        vectors so far in ``known``), appending its runs to ``runs``.
    select : callable
        ``select(plan, screened) -> axes``: the sequences to refine, from ``{axes:
        screened}`` of all.
    points : callable
        ``points(screened) -> points``: the screened runs of one sequence from which the
        second stage runs to convergence.
    refine : callable
        ``refine(programme, point, runs)``: the second stage from one point, appending
        its run to ``runs``.
    idle : Prefetch, optional
        Core evaluations asked for later (:class:`schedopt.design.evaluation.Prefetch`):
        a process that waits for the other makes them meanwhile (the child sends its own
        back). They change no run, only where the time goes.

    Returns
    -------
    screen_runs, refine_runs : dict
        ``{axes: [LocalSolution]}`` of the two stages (refine: the selected sequences).
    info : dict or None
        None without a child; else ``split`` (``"sequences"`` or ``"starts"``),
        ``child_sequences`` (the axes the child screened), ``child_starts`` (the start
        indices it screened, one sequence), ``child_refined`` (the axes it refined, or
        the indices of the points), ``child_wall_s`` [s], ``child_build_s`` [s] (its
        programmes' construction), ``fallback`` (True where this process did part of
        the child's share: the child ended without its result, or its screening could not
        stand because this process's half converged), ``idle_core_evaluations`` and
        ``child_core_evaluations`` (the ``idle`` evaluations made here while waiting and
        those the child made while waiting).
    """
    if len(plan) >= 2 and available(len(plan)):
        return _by_sequences(plan, nlps, bar, screen, select, points, refine, idle)
    if len(plan) == 1 and available(len(plan[0][1])):
        return _by_starts(plan, nlps, bar, screen, points, refine, idle)
    screened, screen_runs, refine_runs = {}, {}, {}
    for seq, start_list in plan:
        screen_runs[seq] = []
        screened[seq] = screen(nlps[seq], start_list, screen_runs[seq], bar)
    for seq in select(plan, screened):
        refine_runs[seq] = _refine_all(nlps[seq], screened[seq], points, refine)
    return screen_runs, refine_runs, None


def _refined(nlp, todo, refine):
    """The second stage from each point of ``todo``: a list of its runs per point."""
    out = []
    for p in todo:
        out.append([])
        refine(nlp, p, out[-1])
    return out


def _refine_all(nlp, screened, points, refine):
    return [r for runs in _refined(nlp, points(screened), refine) for r in runs]


def _kept(local, kept):
    ids = {id(s) for s in kept}
    return [k for k, s in enumerate(local) if id(s) in ids]


def _by_sequences(plan, nlps, bar, screen, select, points, refine, idle):
    """The child screens part of the sequences, and refines those of them selected."""
    mine, theirs = split(plan)

    def life(recv, send, ready):
        t0 = time.perf_counter()
        if idle is not None:
            idle.begin()
        kept, out = {}, []
        for i in theirs:
            seq, start_list = plan[i]
            local = []
            kept[i] = screen(nlps[seq], start_list, local, None)
            out.append((i, local, _kept(local, kept[i]), nlps[seq].build_s))
        send(("screened", out))
        _child_idle(idle, ready)
        selected = recv()
        refined = [(i, _refine_all(nlps[plan[i][0]], kept[i], points, refine)) for i in selected or ()]
        send(("refined", refined, time.perf_counter() - t0, _made(idle)))

    screened, screen_runs, refine_runs = {}, {}, {}

    def screen_here(i):
        seq, start_list = plan[i]
        screen_runs[seq] = []
        screened[seq] = screen(nlps[seq], start_list, screen_runs[seq], bar)

    info = _info("sequences")
    info["child_sequences"] = [list(plan[i][0]) for i in theirs]
    with _Child(life) as child:
        for i in mine:
            screen_here(i)
        _wait(child, idle, info)
        first = child.recv("screened")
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
        theirs_chosen = [i for i in theirs if plan[i][0] in chosen]
        if not child.send(theirs_chosen):
            info["fallback"] = True
        for i, (seq, _) in enumerate(plan):
            if seq in chosen and (i in mine or not child.alive):
                refine_runs[seq] = _refine_all(nlps[seq], screened[seq], points, refine)
        _wait(child, idle, info)
        second = child.recv("refined")
        if second is None:
            if theirs_chosen and first is not None:
                info["fallback"] = True
            for i in theirs_chosen:
                if plan[i][0] not in refine_runs:
                    refine_runs[plan[i][0]] = _refine_all(nlps[plan[i][0]], screened[plan[i][0]], points, refine)
        else:
            for i, local in second[1]:
                refine_runs[plan[i][0]] = local
            info["child_refined"] = [list(plan[i][0]) for i, _ in second[1]]
            info["child_wall_s"] = float(second[2])
            _merged(idle, second[3], info)
            child.finished = True
    return screen_runs, refine_runs, info


def _by_starts(plan, nlps, bar, screen, points, refine, idle):
    """One sequence: the first :data:`HEAD` starts here, then the child screens the second
    half of the rest and refines every second point."""
    seq, start_list = plan[0]
    nlp = nlps[seq]                     # built here, inherited by the child
    n = len(start_list)
    head = min(HEAD, n - 2)
    half = head + (n - head + 1) // 2
    theirs = range(half, n)
    runs, known = [], []
    kept = screen(nlp, start_list, runs, bar, part=range(head), known=known)
    at_fork = len(known)

    def life(recv, send, ready):
        t0 = time.perf_counter()
        if idle is not None:
            idle.begin()
        local = []
        mine = screen(nlp, start_list, local, None, part=theirs, known=list(known))
        send(("screened", local, _kept(local, mine)))
        _child_idle(idle, ready)
        share = recv()
        send(("refined", _refined(nlp, share or (), refine), time.perf_counter() - t0, _made(idle)))

    info = _info("starts")
    info["child_sequences"], info["child_starts"] = [list(seq)], list(theirs)
    with _Child(life) as child:
        kept = kept + screen(nlp, start_list, runs, bar, part=range(head, half), known=known)
        first = None
        if len(known) == at_fork:       # the child's half saw what it would have seen here
            _wait(child, idle, info)
            first = child.recv("screened")
        if first is None:               # ended, or its half needs this half's solutions
            child.end()
            info["fallback"], info["child_starts"] = True, []
            kept = kept + screen(nlp, start_list, runs, bar, part=theirs, known=known)
        else:
            runs.extend(first[1])
            kept = kept + [first[1][k] for k in first[2]]
            if bar is not None:
                bar.update(len(first[1]))
        todo = points(kept)
        share = todo[1::2] if child.alive and len(todo) >= 2 else []
        if not child.send(share):
            share = []
        step = 2 if share else 1
        parts = dict(zip(range(0, len(todo), step), _refined(nlp, todo[::step], refine)))
        _wait(child, idle, info)
        second = child.recv("refined") if child.alive else None
        if second is not None:
            parts.update(zip(range(1, len(todo), 2), second[1]))
            info["child_refined"] = list(range(1, len(todo), 2)) if share else []
            info["child_wall_s"] = float(second[2])
            _merged(idle, second[3], info)
            child.finished = True
        elif share:
            info["fallback"] = True
        missing = [k for k in range(len(todo)) if k not in parts]
        parts.update(zip(missing, _refined(nlp, [todo[k] for k in missing], refine)))
    return {seq: runs}, {seq: [r for k in range(len(todo)) for r in parts[k]]}, info


def both(here, there):
    """``here()`` in this process and ``there()`` in a forked child at once, where :func:`available`.

    For two independent pieces of work whose results do not depend on the order they
    run in: without a child (or where it ends without its result) ``there()`` runs here
    after ``here()``, as a search in one process would run them.

    Parameters
    ----------
    here, there : callable
        The two pieces, without arguments; ``there()`` returns a picklable value.

    Returns
    -------
    mine, theirs
        ``here()`` and ``there()``.
    info : dict or None
        None without a child; else ``child_wall_s`` [s] and ``fallback`` (True where the
        child ended without its result and ``there()`` ran here).
    """
    mine, theirs, info = ahead(here, there, lambda _: True)
    if info is not None:
        del info["wanted"]              # always
    return mine, theirs, info


def ahead(here, there, wanted):
    """``here()`` in this process while a forked child computes ``there()``, which ``wanted`` may drop.

    For a piece of work that a later decision may not need, begun before the decision
    can be made: ``wanted(here())`` decides whether ``there()`` is taken. A child that
    is not wanted is ended at once; without a child (or where it ends without its
    result) a wanted ``there()`` runs here after ``here()``, as one process would run
    them. ``there()`` must not depend on what ``here()`` does to this process's state.

    Parameters
    ----------
    here, there : callable
        The two pieces, without arguments; ``there()`` returns a picklable value.
    wanted : callable
        ``wanted(mine) -> bool``, asked after ``here()``.

    Returns
    -------
    mine, theirs
        ``here()``, and ``there()`` or None where it was not wanted.
    info : dict or None
        None without a child; else ``child_wall_s`` [s], ``fallback`` (True where the
        child ended without its result and ``there()`` ran here) and ``wanted``.
    """
    if not available(2):
        mine = here()
        return mine, there() if wanted(mine) else None, None

    def life(recv, send, ready):
        t0 = time.perf_counter()
        value = there()
        send(("done", value, time.perf_counter() - t0))

    info = {"child_wall_s": 0.0, "fallback": False, "wanted": False}
    with _Child(life) as child:
        mine = here()
        if not wanted(mine):
            return mine, None, info     # leaving the context kills the child
        info["wanted"] = True
        msg = child.recv("done")
        if msg is None:
            info["fallback"] = True
            theirs = there()
        else:
            theirs, info["child_wall_s"] = msg[1], float(msg[2])
            child.finished = True
    return mine, theirs, info

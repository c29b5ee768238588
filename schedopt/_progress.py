"""One progress policy for every long command.

* On a terminal: a tqdm bar on stderr.
* Not on a terminal (a log file, a pipe, CI): plain lines on stderr, one every
  :data:`LINE_INTERVAL` seconds, with done/total, the elapsed time and an estimate
  of the time left; nothing for work that ends sooner.
* ``enabled=False`` (``--no-progress``) shows nothing; ``enabled=True``
  (``--progress``) shows the bar or the lines even for short work.

Progress goes to stderr only, so ``--json`` output on stdout stays one object.
"""

import sys
import time

#: Seconds between two plain progress lines off a terminal.
LINE_INTERVAL = 10.0


def _fmt_seconds(s):
    s = max(0.0, float(s))
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


class _Lines:
    """Periodic plain-text progress lines."""

    def __init__(self, total, desc, unit, stream, interval, initial, always):
        self.total, self.desc, self.unit = total, desc, unit
        self.stream, self.interval = stream, interval
        self.n = initial
        self.start_n = initial
        self.t0 = time.monotonic()
        self.last = self.t0 if not always else self.t0 - interval
        self.printed = False

    def update(self, n=1):
        self.n += n
        now = time.monotonic()
        if now - self.last >= self.interval:
            self.last = now
            self._line(now)

    def _line(self, now):
        elapsed = now - self.t0
        done = self.n - self.start_n
        text = f"{self.desc}: {self.n}/{self.total} {self.unit}" if self.total else f"{self.desc}: {self.n} {self.unit}"
        text += f", elapsed {_fmt_seconds(elapsed)}"
        if self.total and done > 0 and self.n < self.total:
            text += f", about {_fmt_seconds(elapsed / done * (self.total - self.n))} left"
        print(text, file=self.stream, flush=True)
        self.printed = True

    def close(self):
        if self.printed:
            self._line(time.monotonic())


class _Bar:
    def __init__(self, total, desc, unit, stream, initial):
        from tqdm import tqdm
        # No monitor thread (it only tunes bars that update rarely): a process with a
        # second thread cannot fork safely, and the designer and the simulator fork.
        tqdm.monitor_interval = 0
        self._bar = tqdm(total=total, initial=initial, desc=desc, unit=unit, file=stream, leave=False,
                         dynamic_ncols=True)

    def update(self, n=1):
        self._bar.update(n)

    def close(self):
        self._bar.close()


class _Silent:
    def update(self, n=1):
        pass

    def close(self):
        pass


class Progress:
    """Progress of ``total`` steps under the policy of the module docstring.

    Parameters
    ----------
    total : int or None
        Number of steps (None: unknown).
    desc : str
        What is progressing, e.g. ``"simulate"``.
    enabled : bool or None
        True (``--progress``), False (``--no-progress``) or None (automatic).
    unit : str
        Name of a step.
    stream : file, optional
        Default ``sys.stderr``.
    initial : int
        Steps already done (a resumed study).
    interval : float
        Seconds between plain lines [s].
    """

    def __init__(self, total, desc, enabled=None, unit="step", stream=None, initial=0, interval=LINE_INTERVAL):
        stream = sys.stderr if stream is None else stream
        if enabled is False:
            self._impl = _Silent()
        elif getattr(stream, "isatty", lambda: False)():
            self._impl = _Bar(total, desc, unit, stream, initial)
        else:
            self._impl = _Lines(total, desc, unit, stream, interval, initial, always=bool(enabled))

    def update(self, n=1):
        """Advance by ``n`` steps."""
        self._impl.update(n)

    def close(self):
        """End the display (a final line off a terminal if any line was shown)."""
        self._impl.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

"""Progress of long runs on stderr (tqdm): seconds of flight done of the total, the real-time factor, an ETA.

On a terminal the bar is redrawn in place at most every :data:`MININTERVAL_S`; elsewhere (a log
file, a pipe) a line is written at every 10 % (or, without a total, nothing). The real-time
factor and the ETA come from tqdm's exponential moving average of recent progress
(:data:`SMOOTHING`), and the bar starts measuring (and its elapsed time) at the first update,
so the first block (numba compiling, the aircraft trimming, the writer starting) does not spoil
the ETA, and a change of pace shows within seconds. A stderr that goes away (a closed pipe) stops the bar;
the work goes on.
"""

from __future__ import annotations

import io
import sys
import threading

from tqdm import tqdm

#: Weight of the latest interval (about :data:`MININTERVAL_S` of wall time) in tqdm's moving
#: average of the rate: older progress fades with a time constant of about 5 s.
SMOOTHING = 0.05
#: The bar is redrawn, and the rate sampled, at most this often (wall seconds).
MININTERVAL_S = 0.25
#: Lines of a bar of known total, and of one without.
BAR_FORMAT = "{desc}{percentage:5.1f}%|{bar:30}| {n:.0f}/{total:.0f} s of flight, {rtf} [{elapsed}<{remaining}]"
BAR_FORMAT_NO_TOTAL = "{desc}{n:.0f} s of flight, {rtf} [{elapsed}]"


class _FlightBar(tqdm):
    """tqdm with the real-time factor (``{rtf}``), no monitor thread and a plain thread lock."""

    monitor_interval = 0  # no TMonitor thread: a flight may fork or be killed at any moment
    _lock = threading.RLock()  # tqdm's default lock is a multiprocessing one (a semaphore)

    def __init__(self, *args, clock=None, **kwargs):
        super().__init__(*args, **kwargs)
        if clock is not None:  # tests: a clock of their own
            self._time = clock
            self.start_t = self.last_print_t = clock()

    @property
    def format_dict(self):
        d = super().format_dict
        rate = d.get("rate")
        if rate is None and d.get("elapsed"):
            rate = (d["n"] - d.get("initial", 0)) / d["elapsed"]
        d["rtf"] = "?x real time" if not rate else f"{rate:.0f}x real time"
        return d


class _Discard(io.TextIOBase):
    """Where the bar draws when stderr is not a terminal (its lines are written by :class:`ProgressBar`)."""

    def write(self, s):
        return len(s)


class ProgressBar:
    """Progress of work measured in seconds of flight, on stderr.

    Parameters
    ----------
    total_s : float or None
        Seconds of flight to do (None: unknown, no percentage or ETA).
    what : str
        Shown before the bar (e.g. ``"replay"``).
    stream : text stream
        Default ``sys.stderr``.
    enabled : bool
        False: nothing is ever written (``--quiet``).
    clock : callable, optional
        Wall-clock seconds (default tqdm's, ``time.time``); for tests.

    Call :meth:`update` with the seconds done (a flight loop calls the bar itself, once per
    block), and :meth:`done` at the end.
    """

    def __init__(self, total_s: float | None = None, *, what: str = "", stream=None, enabled: bool = True, clock=None):
        self.total_s = float(total_s) if total_s else None
        self.what = what
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.clock = clock
        self.bar: _FlightBar | None = None
        self._last_pct = -10

    def __call__(self, loop) -> None:
        """The flight loop's progress callback (:meth:`app.loop.FlightLoop.run`)."""
        self.update(loop.time_s)

    def update(self, done_s: float, total_s: float | None = None) -> None:
        """``done_s`` seconds of flight done (of ``total_s``, if given: a new total restarts the bar)."""
        if not self.enabled:
            return
        try:
            self._update(float(done_s), total_s)
        except OSError:  # stderr closed (a pipe whose reader left): the work goes on, silently
            self.enabled = False
            if self.bar is not None:
                self.bar.disable = True

    def _update(self, done_s: float, total_s: float | None) -> None:
        if total_s is not None and total_s > 0 and float(total_s) != self.total_s:
            self.done()
            self.total_s, self.bar, self._last_pct = float(total_s), None, -10
        if self.bar is None:  # measuring starts now: the first block's start-up is not a rate
            self.bar = self._bar(done_s)
            return
        self.bar.update(done_s - self.bar.n)
        if not self.tty and self.total_s:
            pct = int(100 * min(1.0, done_s / self.total_s))
            if pct // 10 > self._last_pct // 10:  # a line per tenth reached, 100 % included
                self._last_pct = pct
                self.stream.write(f"{self.bar}\n")
                self.stream.flush()

    def _bar(self, done_s: float) -> _FlightBar:
        # elapsed and the rate count from this first update: the start-up before it is no rate
        return _FlightBar(total=self.total_s, initial=done_s, desc=f"{self.what} " if self.what else "",
                          bar_format=BAR_FORMAT if self.total_s else BAR_FORMAT_NO_TOTAL,
                          file=self.stream if self.tty else _Discard(), ascii=not self.tty, smoothing=SMOOTHING,
                          mininterval=MININTERVAL_S, leave=True, dynamic_ncols=False, clock=self.clock)

    def eta_s(self) -> float | None:
        """Wall-clock seconds left, from recent progress (None: not known yet)."""
        if self.bar is None or not self.total_s:
            return None
        rate = self.bar.format_dict["rate"]
        return None if not rate else max(0.0, self.total_s - self.bar.n) / rate

    def done(self) -> None:
        """End the bar (on a terminal: the last state stays, the next output starts a new line)."""
        if self.bar is None:
            return
        bar, self.bar = self.bar, None
        try:
            bar.close()
        except OSError:
            self.enabled = False

"""Progress that a person can read in a terminal and in a log file alike.

A tqdm bar redraws itself with carriage returns: on a terminal that is one moving line, but written to a file (CI,
``nohup``, a cluster job) every refresh stays, and one run's log becomes tens of kilobytes of repeated bars. So the
default depends on where stderr goes:

* ``"bar"``: a tqdm bar (stderr is a terminal);
* ``"lines"``: plain lines, one when the stage starts, one each time another ~10 % of it is done and one at the
  end, each with the count, the elapsed time, an estimate of the time left and the latest ``set_postfix`` values;
* ``"none"``: nothing.

API (used by ``stjax demo``, ``stjax reproduce``, ``stjax tune`` and :func:`stjax.monte_carlo`)::

    progress_mode(arg=None, stream=None) -> "bar" | "lines" | "none"
        arg: None, True or "auto": "bar" if `stream` (default: sys.stderr) is a terminal, else "lines";
        False: "none"; "bar" / "lines" / "none": itself. Anything else: ValueError (one line).

    Progress(total, desc="", mode=None, *, initial=0, unit="it", stream=None, every=0.1)
        mode: anything progress_mode accepts (resolved with it). A context manager (close() on exit).
        .update(n=1)                  n more units done
        .set_postfix(mapping=None, **values)   values shown after the count (bar) or on the next line (lines)
        .write(text)                  one line of text that does not break the bar (nothing in "none" mode)
        .close()                      the final line (lines mode); idempotent
        .n, .total, .mode             units done, units in all, the resolved mode

``stream`` is looked up when a line is written (``sys.stderr`` by default, so pytest's capture and a redirected
stderr are honoured).
"""

from __future__ import annotations

import sys
import time

__all__ = ["MODES", "progress_mode", "Progress"]

MODES = ("bar", "lines", "none")


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False


def progress_mode(arg=None, stream=None) -> str:
    """The progress mode for ``arg`` (module docstring): ``"bar"``, ``"lines"`` or ``"none"``."""
    if arg is None or arg is True or arg == "auto":
        return "bar" if _isatty(sys.stderr if stream is None else stream) else "lines"
    if arg is False:
        return "none"
    if isinstance(arg, str) and arg in MODES:
        return arg
    raise ValueError(f"progress = {arg!r}: allowed: True, False, 'auto', 'bar', 'lines' or 'none'")


def _fmt_s(s: float) -> str:
    if s < 60:
        return f"{s:.1f} s"
    m, s = divmod(int(round(s)), 60)
    return f"{m} min {s:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"


class Progress:
    """A progress indicator over ``total`` units (module docstring for the API and the three modes)."""

    def __init__(self, total, desc: str = "", mode=None, *, initial: int = 0, unit: str = "it", stream=None,
                 every: float = 0.1):
        self.mode = progress_mode(mode, stream)
        self.total = None if total is None else int(total)
        self.n = int(initial)
        self.desc, self.unit, self.every = desc, unit, float(every)
        self._stream = stream
        self._postfix: dict = {}
        self._closed = False
        self._t0 = time.perf_counter()
        self._n0 = self.n  # units already done at the start (a resumed run): not in the rate
        self._bar = None
        if self.mode == "bar":
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total, initial=self.n, desc=desc, unit=unit, file=self.stream,
                             dynamic_ncols=True)
        elif self.mode == "lines":
            self._step = self._bucket(self.n)
            start = f"{self.n}/{self.total} {unit} done, resumed" if self.n else f"{self.total} {unit}"
            self._line(f"start ({start})")

    @property
    def stream(self):
        return sys.stderr if self._stream is None else self._stream

    def _bucket(self, n) -> int:
        if not self.total:
            return 0
        return int(n * (1.0 / self.every) // self.total) if self.every > 0 else n

    def _line(self, text):
        prefix = f"{self.desc}: " if self.desc else ""
        print(f"{prefix}{text}", file=self.stream, flush=True)

    def _status(self) -> str:
        el = time.perf_counter() - self._t0
        if self.total:
            s = f"{self.n}/{self.total} {self.unit} ({100.0 * self.n / self.total:.0f} %), {_fmt_s(el)}"
            done = self.n - self._n0
            if 0 < done and self.n < self.total:
                s += f", about {_fmt_s(el / done * (self.total - self.n))} left"
        else:
            s = f"{self.n} {self.unit}, {_fmt_s(el)}"
        if self._postfix:
            s += "; " + ", ".join(f"{k}={v}" for k, v in self._postfix.items())
        return s

    def update(self, n: int = 1):
        if self._closed:
            return
        self.n += int(n)
        if self._bar is not None:
            self._bar.update(n)
        elif self.mode == "lines":
            b = self._bucket(self.n)
            if b > self._step and (self.total is None or self.n < self.total):
                self._step = b
                self._line(self._status())

    def set_postfix(self, mapping=None, **values):
        self._postfix = {**dict(mapping or {}), **values}
        if self._bar is not None:
            self._bar.set_postfix(self._postfix)

    def write(self, text: str):
        if self._bar is not None:
            self._bar.write(str(text), file=self.stream)
        elif self.mode == "lines":
            print(text, file=self.stream, flush=True)

    def close(self):
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.mode == "lines":
            self._line(f"done: {self._status()}")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

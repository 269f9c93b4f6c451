"""What every subcommand shares: one-line errors, checked numbers, safe output folders, progress lines.

- :class:`CliError`: raise it with one line of text; ``stjax`` prints ``stjax COMMAND: error: TEXT`` on stderr (and,
  with ``--json``, ``{"error": TEXT, "exit_code": 2}`` on stdout) and exits 2.
- :func:`output_folder`: a command writes into ``DIR.partial`` and the folder is moved to ``DIR`` only when the
  command finishes (the previous complete ``DIR`` is kept as ``DIR.prev``); an interrupted or failed run leaves
  ``DIR`` as it was and says where the partial output is.
- :class:`Progress`: one line per stage with the elapsed time, on stderr (stdout stays clean for ``--json``).
- argparse ``type=`` helpers that reject bad numbers with the option's name and what is allowed.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

EXIT_OK, EXIT_NOT_CERTIFIED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
MARKER = ".stjax-output"  # written into every output folder this CLI completes
ARGV: list = []  # the arguments being parsed (set by stjax.cli.main): a parse error answers in JSON with --json


class CliError(Exception):
    """A user error: its message is one line, naming the option or key, the value and what is allowed."""


# ----------------------------------------------------------------------------------------------------------------
# numbers on the command line


def _number(kind, *, low=None, high=None, low_open=False, allowed=None):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}"
                                             + (f"; allowed: {allowed}" if allowed else "")) from None
        if kind is float and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite; allowed: {allowed or 'a finite number'}")
        bad = (low is not None and (v <= low if low_open else v < low)) or (high is not None and v > high)
        if bad:
            raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed: {allowed}")
        return v

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def add_progress_argument(p):
    """``--progress bar|lines|none`` (default: a bar if stderr is a terminal, else plain lines)."""
    p.add_argument("--progress", choices=("bar", "lines", "none"), default=None,
                   help="bar: progress bars; lines: one plain line per stage and about every 10 %% of a long one "
                        "(for logs); none: quiet. Default: bar if stderr is a terminal, else lines")


def positive_int(text):
    return _number(int, low=1, allowed="an integer >= 1")(text)


def positive_float(text):
    return _number(float, low=0.0, low_open=True, allowed="a number > 0")(text)


def finite_float(text):
    return _number(float, allowed="a finite number")(text)


def float_list(text):
    """Comma-separated finite numbers, e.g. ``27.04,23.04,16,12.25``."""
    parts = [p.strip() for p in str(text).split(",")]
    out = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: {p!r} is not a number; allowed: comma-separated numbers, "
                                             f"e.g. 27.04,23.04,16,12.25") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r}: {p!r} is not finite")
        out.append(v)
    return out


float_list.__name__ = "list of numbers"


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``stjax CMD: error: ...``), JSON with ``--json``."""

    def error(self, message):
        fail(f"{message} (see `{self.prog} --help`)", prog=self.prog, as_json="--json" in ARGV, code=2)


def fail(message, *, prog="stjax", as_json=False, code=EXIT_USAGE):
    """:func:`report_error`, then exit with ``code``."""
    raise SystemExit(report_error(message, prog=prog, as_json=as_json, code=code))


def report_error(message, *, prog="stjax", as_json=False, code=EXIT_USAGE) -> int:
    """Print one error line on stderr (and the JSON object on stdout with ``as_json``); returns ``code``."""
    message = " ".join(str(message).split())  # one line, whatever the source
    if as_json:
        import json

        print(json.dumps({"error": message, "exit_code": code}))
    print(f"{prog}: error: {message}", file=sys.stderr)
    return code


# ----------------------------------------------------------------------------------------------------------------
# progress


class Progress:
    """``[i/n] stage ... (elapsed)`` lines on stderr; ``stage(name)`` is a context manager. ``quiet``: no lines
    (``--progress none``). Progress inside a stage (bars or ~10 % lines) is :mod:`stjax._progress`."""

    def __init__(self, n_stages: int, *, prog: str = "stjax", stream=None, quiet: bool = False):
        self.n, self.i, self.prog, self.quiet = n_stages, 0, prog, quiet
        self.t0 = time.perf_counter()
        self.stream = stream or sys.stderr

    def say(self, text):
        if self.quiet:
            return
        print(f"[{time.perf_counter() - self.t0:7.1f} s] {text}", file=self.stream, flush=True)

    @contextlib.contextmanager
    def stage(self, name):
        self.i += 1
        t = time.perf_counter()
        self.say(f"[{self.i}/{self.n}] {name} ...")
        yield
        self.say(f"[{self.i}/{self.n}] {name} done in {time.perf_counter() - t:.1f} s")

    @property
    def elapsed(self):
        return time.perf_counter() - self.t0


# ----------------------------------------------------------------------------------------------------------------
# output folders


def _dangerous(out: Path) -> str | None:
    res = out.resolve()
    cwd = Path.cwd().resolve()
    if res == Path(res.anchor) or res == Path.home().resolve() or res == cwd or res in cwd.parents:
        return "is the current folder, one of its parents, the home folder or the root"
    if (res / ".git").exists():
        return "holds a .git folder"
    return None


def check_output_folder(out, *, option="--out") -> Path:
    """Refuse, before anything runs, an ``--out`` that cannot become a folder of results; returns the path."""
    out = Path(out)
    if str(out).strip() == "":
        raise CliError(f"{option} '': empty path; allowed: a folder path")
    if out.exists() and not out.is_dir():
        raise CliError(f"{option} {out}: is a file, not a folder; allowed: a new or existing folder")
    why = _dangerous(out) if out.exists() else None
    if why:
        raise CliError(f"{option} {out}: {why}; the previous contents would be moved to {out}.prev; "
                       f"allowed: a folder of its own, e.g. {out / 'out'}")
    parent = out.resolve().parent
    for p in [parent, *parent.parents]:  # the deepest existing ancestor must be a writable folder
        if p.exists():
            if not p.is_dir():
                raise CliError(f"{option} {out}: {p} is a file, not a folder")
            if not os.access(p, os.W_OK | os.X_OK):
                raise CliError(f"{option} {out}: cannot write into {p} (permission denied)")
            try:  # the real test (access() says yes to root on read-only or virtual file systems)
                os.rmdir(tempfile.mkdtemp(prefix=".stjax-probe-", dir=p))
            except OSError as e:
                raise CliError(f"{option} {out}: cannot create a folder in {p}: {e.strerror or e}") from None
            break
    return out


@contextlib.contextmanager
def output_folder(out, *, prog="stjax", option="--out"):
    """Yield a fresh ``DIR.partial`` folder to write into; on success move it to ``DIR`` (old ``DIR`` -> ``DIR.prev``).

    On any exception (Ctrl-C included) ``DIR`` is left as it was and one line on stderr says where the partial
    output is; the exception propagates.
    """
    out = check_output_folder(out, option=option)
    partial = out.with_name(out.name + ".partial")
    prev = out.with_name(out.name + ".prev")
    try:
        if partial.exists():
            shutil.rmtree(partial)
        partial.mkdir(parents=True)
    except OSError as e:
        raise CliError(f"{option} {out}: cannot create {partial}: {e.strerror or e}") from None
    try:
        yield partial
        (partial / MARKER).write_text("written by the stjax command line; complete\n")
    except BaseException:
        kept = f"the previous complete output in {out} is untouched" if out.exists() else f"{out} was not created"
        print(f"{prog}: stopped; {kept}; the partial output is in {partial}", file=sys.stderr, flush=True)
        raise
    if out.exists():
        if prev.exists():
            shutil.rmtree(prev)
        out.rename(prev)
    partial.rename(out)

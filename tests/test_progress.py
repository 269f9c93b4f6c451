"""stjax._progress: a bar on a terminal, plain lines (start, ~every 10 %, end) in a log, nothing on request."""

import io
import re

import pytest

from stjax._progress import Progress, progress_mode


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_mode_follows_the_terminal_unless_named():
    assert progress_mode(None, _Tty()) == progress_mode(True, _Tty()) == progress_mode("auto", _Tty()) == "bar"
    assert progress_mode(None, io.StringIO()) == progress_mode(True, io.StringIO()) == "lines"
    assert progress_mode(False) == progress_mode("none", _Tty()) == "none"
    assert progress_mode("lines", _Tty()) == "lines" and progress_mode("bar", io.StringIO()) == "bar"
    for bad in ("verbose", 1, 0):
        with pytest.raises(ValueError, match="allowed: True, False, 'auto', 'bar', 'lines' or 'none'"):
            progress_mode(bad)


def test_lines_are_one_at_start_one_per_tenth_and_one_at_the_end():
    s = io.StringIO()
    with Progress(60, "tune st", "lines", stream=s) as p:
        for i in range(60):
            p.set_postfix(obj=f"{1.0 / (i + 1):.3g}")
            p.update()
    lines = s.getvalue().splitlines()
    assert len(lines) == 11 and all(ln.startswith("tune st: ") for ln in lines), lines
    assert "start (60 it)" in lines[0] and re.search(r"6/60 it \(10 %\), [\d.]+ s, about .* left; obj=0.167", lines[1])
    assert re.search(r"done: 60/60 it \(100 %\), [\d.]+ s; obj=0.0167$", lines[-1]), lines[-1]
    assert "\r" not in s.getvalue()


def test_lines_of_a_resumed_or_short_stage_and_none():
    s = io.StringIO()
    p = Progress(3, "mc", "lines", initial=1, unit="chunk", stream=s)
    p.update()
    p.update()
    p.close()
    p.close()  # idempotent
    lines = s.getvalue().splitlines()
    assert lines[0] == "mc: start (1/3 chunk done, resumed)" and lines[-1].startswith("mc: done: 3/3 chunk")
    assert len(lines) == 3  # 2/3 crossed a tenth; 3/3 is the end line
    s = io.StringIO()
    with Progress(5, "quiet", False, stream=s) as p:
        p.update(5)
        p.write("not shown")
    assert s.getvalue() == ""


def test_bar_mode_draws_tqdm():
    s = _Tty()
    with Progress(4, "bar", "bar", stream=s) as p:
        p.update(4)
        p.set_postfix(x=1)
    assert "4/4" in s.getvalue() and "\r" in s.getvalue()

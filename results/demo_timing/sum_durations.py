"""Sum a pytest ``--durations`` log per test file (setup + call + teardown), optionally beside another log.

    python results/demo_timing/sum_durations.py AFTER.log [BEFORE.log]
    python results/demo_timing/sum_durations.py --cpu CPU.tsv [BEFORE_CPU.tsv]

(--cpu: the per-test CPU log that tests/conftest.py writes with STJAX_TEST_CPU_LOG=FILE: CPU seconds of the worker
and of the children it waited for, which the machine's load does not inflate; its wall column is summed too.)

Prints a markdown table, largest first: the file, its summed seconds (and the before log's), and the number of
duration lines. A log written with ``--durations=N`` lists only the N slowest phases: its sums are lower bounds
(marked with >=). Durations are wall seconds of each phase in its xdist worker, so on a loaded machine they grow
with the load; the table says nothing about which phases overlapped.
"""

from __future__ import annotations

import re
import sys
from collections import defaultdict

LINE = re.compile(r"^\s*([\d.]+)s\s+(setup|call|teardown)\s+(\S+?\.py)::")
HEAD = re.compile(r"slowest (\d+ )?durations")


def per_file(path):
    """``({file: seconds}, complete)``: complete is False when the log lists only the slowest N phases."""
    sums, complete = defaultdict(float), True
    with open(path, errors="replace") as f:
        for line in f:
            h = HEAD.search(line)
            if h:
                complete = h.group(1) is None  # "slowest durations" (--durations=0) lists every phase
            m = LINE.match(line)
            if m:
                sums[m.group(3)] += float(m.group(1))
    return dict(sums), complete


def per_file_cpu(path, column=1):
    """``({file: seconds}, True)`` from a STJAX_TEST_CPU_LOG file (column 1: CPU, 2: wall)."""
    sums = defaultdict(float)
    with open(path) as f:
        for line in f:
            parts = line.rstrip("\n").split("\t")
            if len(parts) == 3:
                sums[parts[0].split("::", 1)[0]] += float(parts[column])
    return dict(sums), True


def main(argv):
    read = per_file
    if argv and argv[0] == "--cpu":
        read, argv = per_file_cpu, argv[1:]
    after, a_ok = read(argv[0])
    before, b_ok = read(argv[1]) if len(argv) > 1 else ({}, True)
    files = sorted(set(after) | set(before), key=lambda k: -max(after.get(k, 0.0), before.get(k, 0.0)))
    mark = lambda ok: "" if ok else ">= "  # noqa: E731
    head = ("| file | after [s] | before [s] |" if before else "| file | seconds |")
    print(head)
    print("|---|---:|" + ("---:|" if before else ""))
    for k in files:
        row = f"| {k} | {mark(a_ok)}{after.get(k, 0.0):.1f} |"
        if before:
            row += f" {mark(b_ok)}{before.get(k, 0.0):.1f} |" if k in before else " - |"
        print(row)
    tot = f"| total | {mark(a_ok)}{sum(after.values()):.1f} |"
    if before:
        tot += f" {mark(b_ok)}{sum(before.values()):.1f} |"
    print(tot)


if __name__ == "__main__":
    main(sys.argv[1:])

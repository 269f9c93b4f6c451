#!/bin/bash
# The full-scale fronts as they were run (2 shared CPU cores, load 9-17 from other work), from the repository root.
# 1. The script's defaults; stopped (SIGTERM) once explicit w = 0.01 had landed, when the first points showed that
#    five weights per law plus the hand grids would not fit in about an hour: explicit 0.005 and 0.01 and implicit
#    0.005 come from this invocation (run.log).
#   .venv/bin/python tuning/implicit_vs_explicit.py --out results/tuning/implicit_vs_explicit_full
# 2. Four weights per law (explicit 0.005, 0.01, 0.02, 0.04; implicit 0.005, 0.02, 0.32, 1.28), then the paper's point
#    and both hand grids (run2.log); the script resumes from the finished points.
set -e
O=results/tuning/implicit_vs_explicit_full
P=".venv/bin/python tuning/implicit_vs_explicit.py --out $O"
time $P --laws explicit implicit --weights 0.02 --no-hand
time $P --laws explicit --weights 0.04 --no-hand
time $P --laws implicit --weights 0.32 1.28 --no-hand
time $P --laws explicit implicit --weights 0.02

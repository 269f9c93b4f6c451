#!/bin/bash
# The full arm-st run (tuning/arm_st_full.toml: 4096 held-out realisations x 19 s, the hand grid, the paper's gains,
# CMA-ES and random search at the tuner's rollouts and CMA-ES at 3x) and then the tuned Pareto front over five
# chattering weights on the same held-out realisations, in one process (one compile of each function):
#   bash tuning/full_gpu.sh OUTDIR      -> OUTDIR/arm_st_full/tuned.json, OUTDIR/pareto/pareto.{json,png}
set -e
OUTDIR=${1:-results/tuning}
export PYTHONUNBUFFERED=1
python3 tuning/pareto.py --base "$OUTDIR/arm_st_full/tuned.json" --config tuning/arm_st_full.toml \
    --out "$OUTDIR/pareto" --weights 0.005 0.01 0.02 0.04 0.08

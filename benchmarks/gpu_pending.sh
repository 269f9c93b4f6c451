#!/bin/bash
# Every GPU measurement the docs list as "not measured", in one run, most important first. Each step has its own
# time limit (under the device's 10 minutes a command) and its own log; a step that fails or runs out of time is
# recorded in STATUS.tsv and the next one runs.
#   bash benchmarks/gpu_pending.sh [OUT [STEP...]]   (from the repository root on the GPU machine; OUT defaults to
#   results/gpu_pending; STEP: the steps' numbers below, all by default). A machine lent for 10 minutes a command
#   takes one or two steps a call: `bash benchmarks/gpu_pending.sh $OUT 1`, then `... $OUT 2 3`, and so on.
# wheels/ may hold wheels the GPU image lacks (cma for the tuning runs); they are installed into /tmp/site first.
# What each step measures and where its numbers go in the docs:
#   1 tuning/gpu_check.sh            the default `stjax tune arm-st` cold and warm (docs/tuning.md, issue-21 goals:
#                                    60 s cold, 30 s warm; last measured 266 s / 75 s at 5529a7e)
#   2 compile_probe.py short         the training rollouts' compile alone (docs/tuning.md)
#   3 benchmarks.pathwise            pathwise gradients through the kernel's tangents against the fast path
#                                    (benchmarks/results/pathwise_gpu.json; docs/tuning.md "Which engine differentiates")
#   4 benchmarks.ab --engine pallas  the plain loop on the kernel, fd64dcc against this tree, float32 and float64
#                                    (docs/performance.md, "GPU kernel")
#   5 experiments.precision          float32 against float64 on the kernel (docs/precision.md)
#   6 experiments.windup --engine pallas   the overload study on the kernel, 1000 x 19 s (docs/windup.md)
#   7 tuning/methods_vs_time.py      validation objective against wall time per method (docs/tuning.md)
set -uo pipefail
OUT=${1:-results/gpu_pending}
shift || true
ONLY=" $* "
mkdir -p "$OUT"
source tuning/gpu_env.sh
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader > "$OUT/gpu.txt" 2>&1 || true
git rev-parse HEAD > "$OUT/tree.txt" 2>/dev/null || echo "(no git: a copy of the working tree)" > "$OUT/tree.txt"
[ -f "$OUT/STATUS.tsv" ] || printf 'step\tlimit_s\twall_s\trc\n' > "$OUT/STATUS.tsv"

want() { [ "$ONLY" = "  " ] || [[ "$ONLY" == *" $1 "* ]]; }  # want N: step N was asked for (or all were)

step() {  # step NAME LIMIT_S COMMAND...: NAME starts with the step's number
  local name=$1 limit=$2; shift 2
  local t0 t1 rc
  want "${name%%_*}" || return 0
  t0=$(date +%s)
  timeout "$limit" "$@" > "$OUT/$name.log" 2>&1
  rc=$?
  t1=$(date +%s)
  printf '%s\t%s\t%s\t%s\n' "$name" "$limit" "$((t1 - t0))" "$rc" >> "$OUT/STATUS.tsv"
  echo "$name: rc $rc after $((t1 - t0)) s (limit $limit s)"
}

step 1_gpu_check 590 bash tuning/gpu_check.sh "$OUT/gpu_check"
step 2_compile_probe 300 python3 results/tuning/gpu_check_h100/compile_probe.py short
step 3_pathwise 590 python3 -m benchmarks.pathwise --json "$OUT/pathwise_gpu.json" --batch 1024 --horizon 2 \
  --backends pallas,fast
# The A/B's before tree: fd64dcc's stjax/ from git, or (a copy of the working tree has no history) from
# wheels/ab_base_stjax.tar.gz, made here by `git archive fd64dcc stjax | gzip > wheels/ab_base_stjax.tar.gz`.
mkdir -p /tmp/ab_base
git archive fd64dcc stjax 2>/dev/null | tar -x -C /tmp/ab_base 2>/dev/null \
  || { [ -f wheels/ab_base_stjax.tar.gz ] && tar -xzf wheels/ab_base_stjax.tar.gz -C /tmp/ab_base; }
if [ -d /tmp/ab_base/stjax ]; then
  for dt in float32 float64; do
    step "4_ab_pallas_$dt" 290 python3 -m benchmarks.ab --trees /tmp/ab_base,. --engine pallas --dtype "$dt" \
      --n 1048576 --horizon 0.2 --chunk 0 --reps 8 --bits --opcount --json "$OUT/ab_gpu_pallas_$dt.json"
  done
elif want 4; then
  printf '4_ab_pallas\t-\t0\tskipped: no git history for fd64dcc in this copy\n' >> "$OUT/STATUS.tsv"
fi
step 5_precision_fast 290 python3 -m experiments.precision --out "$OUT/precision" --n 4096 --horizon 10 \
  --engines pallas,fast
step 5_precision_generic 290 python3 -m experiments.precision --out "$OUT/precision_generic" --n 1024 --horizon 10 \
  --engines pallas,generic --families paper,random-phase
step 6_windup_pallas 590 python3 -m experiments.windup --out "$OUT/windup_pallas" --n 1000 --chunk 1000 \
  --horizon 19.0 --engine pallas
step 7_methods_vs_time 590 python3 tuning/methods_vs_time.py --out "$OUT/methods_vs_time"
cat "$OUT/STATUS.tsv"

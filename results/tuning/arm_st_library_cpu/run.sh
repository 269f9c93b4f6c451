#!/bin/bash
# The default `stjax tune arm-st` on this machine's 2 CPU cores (scale auto -> cpu), from a cold process with an
# empty persistent compilation cache, then the same command again (--no-resume) with the cache warm.
#   bash results/tuning/arm_st_library_cpu/run.sh
set -euo pipefail
D=results/tuning/arm_st_library_cpu
export STJAX_COMPILE_CACHE=$(mktemp -d /tmp/stjax_xla_cpu.XXXX)
for run in cold warm; do
  uptime > $D/${run}_load.txt
  /usr/bin/time -v .venv/bin/stjax tune arm-st --out /tmp/arm_st_cpu_$run --progress lines --no-resume > $D/${run}.log 2>&1
  uptime >> $D/${run}_load.txt
  cp /tmp/arm_st_cpu_$run/tuned.json $D/${run}_tuned.json
done

#!/bin/bash
# The tuning issue's GPU check: the default `stjax tune arm-st` (scale "auto" -> "gpu" on a GPU: >= 1024 training
# realisations per iteration, every design held out on >= 65,536 realisations x 19 s, float64) from a cold process
# with an empty persistent compilation cache, then the same command again with the cache warm.
#   bash tuning/gpu_check.sh [RESULTS_DIR]   -> RESULTS_DIR/gpu_check.json, RESULTS_DIR/{cold,warm}_tuned.json
# Run from the repository root on the GPU machine. If wheels/ holds wheels (cma, which the GPU image lacks), they are
# installed into /tmp/site first.
set -euo pipefail
RES=${1:-results/tuning/gpu_check}
mkdir -p "$RES"
source tuning/gpu_env.sh
CACHE=$(mktemp -d /tmp/stjax_xla.XXXX)
WORK=$(mktemp -d /tmp/stjax_tune.XXXX)
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader > "$RES/gpu.txt" || true
for run in cold warm; do
  t0=$(date +%s%N)
  python3 -m stjax.cli tune arm-st --out "$WORK/$run" --compile-cache "$CACHE" --no-progress 2>&1 | tee "$RES/${run}.log"
  t1=$(date +%s%N)
  echo "$run $(( (t1 - t0) / 1000000 ))e-3" >> "$WORK/walls.txt"
  cp "$WORK/$run/tuned.json" "$RES/${run}_tuned.json"
done
python3 - "$RES" "$WORK/walls.txt" <<'PY'
import json, sys, platform
res, walls = sys.argv[1], dict(l.split() for l in open(sys.argv[2]))
out = {"command": "bash tuning/gpu_check.sh", "gpu": open(f"{res}/gpu.txt").read().strip(), "host": platform.node()}
for run in ("cold", "warm"):
    d = json.load(open(f"{res}/{run}_tuned.json"))
    t = d["timings"]
    out[run] = {"process_wall_s": float(walls[run]), "tuned_json_wall_s": d["wall_time_s"],
                "phases": {k: {kk: round(vv, 3) if isinstance(vv, float) else vv for kk, vv in v.items()}
                           for k, v in t.items() if isinstance(v, dict)},
                "device": d["device"], "scale": d.get("scale"), "train_batch": d["config"]["train_batch"],
                "heldout_n": d["heldout"]["n"], "targets": d.get("targets", {}).get("tuned"),
                "heldout_tuned": d["heldout"]["tuned"], "heldout_paper": d["heldout"]["paper"],
                "heldout_cma_es": d["heldout"]["baseline"], "heldout_random": d["heldout"]["random_search"]}
out["goal"] = {"cold_le_60s": out["cold"]["process_wall_s"] <= 60, "warm_le_30s": out["warm"]["process_wall_s"] <= 30}
json.dump(out, open(f"{res}/gpu_check.json", "w"), indent=1)
print(json.dumps({k: out[k] for k in ("gpu", "goal")}), {r: out[r]["process_wall_s"] for r in ("cold", "warm")})
PY

# Sourced by the GPU scripts (tuning/gpu_check.sh, benchmarks/gpu_pending.sh) from the repository root: unbuffered
# Python, the wheels in wheels/ that the GPU image lacks (cma) installed into /tmp/site, and this checkout first on
# PYTHONPATH.
export PYTHONUNBUFFERED=1
if ls wheels/*.whl >/dev/null 2>&1; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site wheels/*.whl
  export PYTHONPATH=/tmp/site:${PYTHONPATH:-}
fi
export PYTHONPATH=$PWD:${PYTHONPATH:-}

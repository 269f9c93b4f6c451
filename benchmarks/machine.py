"""What every benchmark record says about the machine it ran on: CPU and device description, nominal peak flop
rates, load average, peak memory; the timing loop and the record line a child process prints."""

from __future__ import annotations

import json
import os
import platform
import time

RECORD = "BENCHRECORD "

# Vector (non-tensor-core) rates from NVIDIA's H100 SXM5 datasheet [flop/s]; H200 has the same SMs and clocks.
GPU_PEAK = {"float32": 67e12, "float64": 34e12}


def emit(rec):
    """Print one record for the parent process (one line, prefixed by :data:`RECORD`)."""
    print(RECORD + json.dumps(rec), flush=True)


def cpu_info():
    info = {"cpu_model": platform.processor() or "", "cpu_cores": os.cpu_count(), "cpu_flags": ""}
    try:
        with open("/proc/cpuinfo") as f:
            text = f.read()
        for line in text.splitlines():
            k, _, v = line.partition(":")
            k, v = k.strip(), v.strip()
            if k == "model name" and not info.get("cpu_model_name"):
                info["cpu_model_name"] = v
            elif k == "bogomips" and "bogomips" not in info:
                info["bogomips"] = float(v)
            elif k == "flags" and not info["cpu_flags"]:
                info["cpu_flags"] = v
    except OSError:
        pass
    flags = info.pop("cpu_flags").split()
    info["avx512f"] = "avx512f" in flags
    info["avx2"] = "avx2" in flags
    return info


def cpu_peak(dtype, n_cores):
    """Nominal peak flop rate of the CPU: cores x clock x flops/cycle. The clock is BogoMIPS / 2 (the TSC rate of
    a KVM guest; turbo not counted) and flops/cycle assumes two FMA ports: AVX-512 gives 8 doubles or 16 floats
    per vector, times 2 (FMA) times 2 ports. An upper bound; no measurement."""
    info = cpu_info()
    ghz = info.get("bogomips", 4000.0) / 2 / 1e3
    lanes64 = 8 if info["avx512f"] else 4 if info["avx2"] else 2
    lanes = lanes64 * (2 if dtype == "float32" else 1)
    return n_cores * ghz * 1e9 * lanes * 2 * 2, f"{n_cores} cores x {ghz:.2f} GHz x {lanes} lanes x 2 (FMA) x 2 ports"


def device_info():
    import jax

    d = jax.devices()[0]
    info = {"platform": d.platform, "device_kind": d.device_kind, "n_devices": len(jax.devices()),
            "jax_version": jax.__version__}
    try:
        import jaxlib

        info["jaxlib_version"] = jaxlib.__version__
    except Exception:
        pass
    import numpy

    info["numpy_version"] = numpy.__version__
    info.update(cpu_info())
    info["python"] = platform.python_version()
    return info


def peak(dtype, n_devices):
    """The nominal peak flop rate of ``n_devices`` devices of the first device's kind, and where it comes from."""
    import jax

    d = jax.devices()[0]
    if d.platform == "gpu" and ("H100" in d.device_kind or "H200" in d.device_kind):
        return GPU_PEAK[dtype] * n_devices, "NVIDIA datasheet, H100 SXM5 vector (non-tensor) rate per GPU"
    if d.platform == "cpu":
        return cpu_peak(dtype, os.cpu_count())
    return None, "unknown device"


def load():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def peak_memory():
    """The process's peak resident memory, and the device's peak bytes in use where it reports them (GPU)."""
    import resource

    import jax

    d = jax.devices()[0]
    out = {"host_maxrss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}
    try:
        st = d.memory_stats()
        if st:
            out["device_peak_bytes_in_use"] = int(st.get("peak_bytes_in_use", 0))
            out["device_bytes_limit"] = int(st.get("bytes_limit", 0))
    except Exception:
        pass
    return out


def time_calls(fn, args, budget_s, max_reps=5, warm=True):
    """``(best, median, reps)`` seconds of ``fn(*args)`` after one warm-up call (``warm=False``: the caller made
    it): up to ``max_reps`` calls, fewer once ``budget_s`` has passed."""
    import jax

    if warm:
        jax.block_until_ready(fn(*args))
    times = []
    t_start = time.perf_counter()
    while len(times) < max_reps:
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - t_start > budget_s:
            break
    times.sort()
    return times[0], times[len(times) // 2], len(times)

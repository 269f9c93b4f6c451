"""Gradient diagnostics of the arm-st tuning objective against the horizon, in float64 and float32.

    python tuning/gradient_diagnostics.py --out results/tuning/gradient_diagnostics [--gains tuned.json]

Runs :func:`stjax.arm_gradient_diagnostics` once per dtype (each in its own process: the dtype is a process-wide
JAX setting) and writes ``diagnostics.json`` and ``diagnostics.png`` (gradient norm and variance against the
horizon, the share of exploding per-realisation gradients, agreement with central finite differences of the same
smoothed objective).
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path


def one(dtype, args):
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import stjax

    gains = None
    if args.gains:
        gains = json.loads(Path(args.gains).read_text())["gains"]
    return stjax.arm_gradient_diagnostics(tuple(args.horizons), gains=gains, margin=args.margin, slope=args.slope,
                                          batch=args.batch, width=args.width, seed=args.seed)


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 2, figsize=(10, 7))
    for dtype, r in res.items():
        rows = r["rows"]
        T = [x["horizon_s"] for x in rows]
        ls = "-" if dtype == "float64" else "--"
        axs[0, 0].plot(T, [x["grad_norm_mean"] for x in rows], "o" + ls, label=f"plain mean ({dtype})")
        axs[0, 0].plot(T, [x["grad_norm_robust"] for x in rows], "s" + ls, label=f"robust ({dtype})")
        axs[0, 0].plot(T, [x["fd_norm"] for x in rows], "k^" + ls, label=f"central FD ({dtype})")
        axs[0, 0].plot(T, [x["row_norm_max"] for x in rows], "x" + ls, label=f"largest row ({dtype})")
        axs[0, 1].plot(T, [x["grad_var_mean"] for x in rows], "o" + ls, label=f"plain mean ({dtype})")
        axs[0, 1].plot(T, [x["grad_var_robust"] for x in rows], "s" + ls, label=f"robust ({dtype})")
        axs[1, 0].plot(T, [x["exploding_fraction"] for x in rows], "o" + ls, label=f"dropped ({dtype})")
        axs[1, 0].plot(T, [x["nonfinite_fraction"] for x in rows], "x" + ls, label=f"non-finite ({dtype})")
        axs[1, 1].plot(T, [x["cos_fd_mean"] for x in rows], "o" + ls, label=f"plain mean ({dtype})")
        axs[1, 1].plot(T, [x["cos_fd_robust"] for x in rows], "s" + ls, label=f"robust ({dtype})")
    for ax in axs.flat:
        ax.set_xscale("log")
        ax.set_xlabel("horizon [s]")
        ax.legend(fontsize=6)
    axs[0, 0].set_yscale("log")
    axs[0, 0].set_ylabel("gradient norm")
    axs[0, 1].set_yscale("log")
    axs[0, 1].set_ylabel("variance of the batch gradient (trace)")
    axs[1, 0].set_ylabel("share of per-realisation rows")
    axs[1, 1].set_ylabel("cosine with central differences")
    axs[1, 1].set_ylim(-1.05, 1.05)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    p.add_argument("--gains", default=None, help="a tuned.json whose gains to diagnose (default: a hand point)")
    p.add_argument("--margin", type=float, default=2.0)
    p.add_argument("--slope", type=float, default=20.0)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--width", type=float, default=0.05)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--horizons", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0, 4.0, 8.0])
    p.add_argument("--dtypes", nargs="+", default=["float64", "float32"])
    p.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.one:
        (out / f"diagnostics_{args.one}.json").write_text(json.dumps(one(args.one, args), indent=1))
        return
    res = {}
    for dtype in args.dtypes:
        subprocess.run([sys.executable, *sys.argv, "--one", dtype], check=True, env=dict(os.environ))
        res[dtype] = json.loads((out / f"diagnostics_{dtype}.json").read_text())
        for r in res[dtype]["rows"]:
            print(dtype, {k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()}, flush=True)
    (out / "diagnostics.json").write_text(json.dumps({"command": " ".join(sys.argv), **res}, indent=1))
    plot(res, out / "diagnostics.png")


if __name__ == "__main__":
    main()

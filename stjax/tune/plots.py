"""Figures of a tuning run: convergence, before/after tracking on one held-out realisation, held-out IAE
distributions, and the chattering-IAE plane with the hand grid."""

from __future__ import annotations

import jax
import numpy as np

from ..simulate import simulate
from .objective import _controller

__all__ = ["plot_report"]


def _on_cpu(tree):
    """``tree`` with its JAX arrays moved to the host CPU (other leaves as they are: Python numbers stay static)."""
    cpu = jax.devices("cpu")[0]
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, cpu) if isinstance(x, jax.Array) else x, tree)


def plot_report(result, out, plant, task, designs, kind_of, hkey, iae_arrays, family):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # convergence
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    ax = axs[0]
    for kind, hist in result["history"].items():
        ax.plot([h["rollouts"] for h in hist], [h["objective"] for h in hist], label=f"ZO-Adam ({kind}, batch objective)")
    for name, hist in result["baseline_history"].items():
        if hist:
            ax.plot([h["rollouts"] for h in hist], [h["best"] for h in hist], "--", label=f"{name} (best on batch)")
    ax.set_xlabel("rollouts used"); ax.set_ylabel("objective J (training batch; log-IAE + chattering)")
    ax.legend(fontsize=7)
    ax = axs[1]
    for kind, hist in result["history"].items():
        it = [h["iteration"] for h in hist]
        sl = np.asarray([h.get("surface_slope", [np.nan] * 4) for h in hist])
        mg = np.asarray([h.get("k2_over_L", [np.nan] * 4) for h in hist])
        for j in range(sl.shape[1]):
            ax.plot(it, sl[:, j], "-", color=f"C{j}", label=f"slope, joint {j + 1} ({kind})")
            ax.plot(it, 100 * mg[:, j], ":", color=f"C{j}", label=f"100 k2/L, joint {j + 1} ({kind})")
    ax.set_yscale("log"); ax.set_xlabel("iteration"); ax.set_ylabel("surface slope [1/s]  /  100 k2 / L")
    ax.legend(fontsize=5, ncol=2)
    fig.tight_layout(); fig.savefig(out / "convergence.png", dpi=120); plt.close(fig)

    # held-out IAE distributions
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, v in iae_arrays.items():
        if name.startswith("hand") and name != "hand_m2_s20":
            continue
        v = np.sort(np.where(np.isfinite(v), v, 1e6))
        ax.plot(v, 1 - np.arange(v.size) / v.size, label=name)
    ax.set_xscale("log"); ax.set_yscale("log"); ax.set_xlabel("held-out total IAE [rad s]")
    ax.set_ylabel("fraction of realisations above"); ax.legend(fontsize=7); fig.tight_layout()
    fig.savefig(out / "iae_distribution.png", dpi=120); plt.close(fig)

    # chattering-IAE plane
    h = result["heldout"]["full"]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for name, m in h.items():
        style = {"tuned": ("r*", 12), "paper": ("ks", 7), "cma_es": ("b^", 8), "random_search": ("gv", 8),
                 "plain_st_tuned": ("m*", 10), "plain_ist_tuned": ("m*", 10), "initial": ("co", 6)}.get(name, ("x", 5))
        ax.plot(m["chattering_index"], m["iae_mean"], style[0], ms=style[1],
                label=None if name.startswith("hand") else name)
        if name.startswith("hand"):
            ax.annotate(name[5:], (m["chattering_index"], m["iae_mean"]), fontsize=5)
    ax.set_xscale("log"); ax.set_yscale("log"); ax.set_xlabel("chattering index [N m/s]")
    ax.set_ylabel("held-out mean IAE [rad s]"); ax.legend(fontsize=7); fig.tight_layout()
    fig.savefig(out / "pareto.png", dpi=120); plt.close(fig)

    # before/after on one held-out realisation of the run's family. One realisation's 19 s loop is sequential
    # work: on the host CPU, where a GPU run's figures phase spent about 20 of its 25 s running it on the GPU
    # (results/tuning/gpu_check_h100, not re-measured there since).
    dist = family(jax.random.fold_in(hkey, 0))
    fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for name in ("paper", "tuned"):
        c = _controller(plant.arm, designs[name], kind_of[name], plant.tau_max, None)
        with jax.default_device(jax.devices("cpu")[0]):
            sol = simulate(*_on_cpu((plant, c, task, dist)), horizon=result["heldout"]["horizon_s"], dt=1e-3,
                           record_every=10)
        tr = sol.trajectory
        t = np.asarray(tr["t"])
        e = np.asarray(tr["q_ref"]) - np.asarray(tr["q"])
        axs[0].plot(t, np.abs(e).sum(1), label=name)
        axs[1].plot(t, np.asarray(tr["tau"])[:, 3], label=name, lw=0.6)
    axs[0].set_yscale("log"); axs[0].set_ylabel("sum |e| [rad]"); axs[1].set_ylabel("tau_4 [N m]")
    axs[1].set_xlabel("t [s]"); axs[0].legend(fontsize=7); fig.tight_layout()
    fig.savefig(out / "before_after.png", dpi=120); plt.close(fig)

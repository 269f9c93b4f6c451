"""Figures of an exoskeleton tuning run: convergence (objective against rollouts for the tuner and both baselines;
the design's pole magnitudes and gains over the iterations) and before/after tracking on the paper's case 2."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_exo_report"]


def plot_exo_report(result, out, trajs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist = result["history"]["istsmc"]
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    ax = axs[0]
    if hist:
        ax.plot([h["rollouts"] for h in hist], [h["objective"] for h in hist], label="ZO-Adam (batch objective)")
    for name, bh in result["baseline_history"].items():
        if bh:
            ax.plot([h["rollouts"] for h in bh], [h["best"] for h in bh], "--", label=f"{name} (best on batch)")
    ax.set_xlabel("rollouts used")
    ax.set_ylabel("objective J (training batch; log-IAE + chattering)")
    ax.legend(fontsize=7)
    ax = axs[1]
    if hist:
        it = [h["iteration"] for h in hist]
        poles = -np.asarray([h["poles"] for h in hist])  # (iterations, 3, 2)
        for j in range(2):
            for i in range(3):
                ax.plot(it, poles[:, i, j], "-", color=f"C{j}", lw=0.8,
                        label=f"|pole|, joint {j + 1}" if i == 0 else None)
            k1, k2 = (np.asarray([h[k][j] for h in hist]) for k in ("k1", "k2"))
            ax.plot(it, k2 / 1e3, ":", color=f"C{j}", label=f"k2 / 1000, joint {j + 1}")
            ax.plot(it, k1 / 10, "--", color=f"C{j}", label=f"k1 / 10, joint {j + 1}")
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("|pole| [1/s]  /  k2 / 1000  /  k1 / 10")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "convergence.png", dpi=120)
    plt.close(fig)

    if not trajs:
        return
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for name, tr in trajs.items():
        t = tr["t"]
        e = np.abs(tr["q_ref"] - tr["q"])
        for j in range(2):
            axs[j].plot(t, np.maximum(e[:, j], 1e-9), label=name, lw=0.8)
        axs[2].plot(t, tr["tau"][:, 1], label=name, lw=0.6)
    for j in range(2):
        axs[j].set_yscale("log")
        axs[j].set_ylabel(f"|e_{j + 1}| [rad]")
    axs[2].set_ylabel("tau_2 [N m]")
    axs[2].set_xlabel("t [s]")
    axs[0].set_title("the paper's case 2: actuator gain x1.5 on joint 2 from 5.9 s, no other disturbance", fontsize=8)
    axs[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "before_after.png", dpi=120)
    plt.close(fig)

"""The plot of a benchmark run: realisation-steps per second against batch size, one panel per loop, one line per
backend and dtype (and device count)."""

from __future__ import annotations

LOOPS = {"arm-st-rk4": "arm super-twisting closed loop, RK4, dt = 1 ms",
         "exo-istsmc-rk4": "exoskeleton ISTSMC loop, RK4, dt = 1 ms, Ts = 10 ms"}


def plot(records, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loops = [k for k in LOOPS if any(r.get("name") == k and "realisation_steps_per_s" in r for r in records)]
    loops = loops or ["arm-st-rk4"]
    fig, axes = plt.subplots(1, len(loops), figsize=(8 * len(loops), 5.5), squeeze=False)
    dev = next((r.get("device") for r in records if r.get("device")), "")
    for ax, loop in zip(axes[0], loops):
        series = {}
        for r in records:
            if r.get("name") != loop or "realisation_steps_per_s" not in r:
                continue
            lab = f"{r['backend']} {r['dtype']}" + (f" x{r['n_devices']} dev" if r.get("n_devices", 1) > 1 else "")
            series.setdefault(lab, []).append((r["batch"], r["realisation_steps_per_s"]))
        for lab, pts in sorted(series.items()):
            pts.sort()
            b, v = zip(*pts)
            style = "--" if lab.startswith(("numpy", "pinocchio")) else "-"
            ax.loglog(b, v, style, marker="o", label=lab)
        ax.set_xlabel("batch (realisations per call)")
        ax.set_ylabel("realisation-steps / s")
        ax.set_title(f"{LOOPS[loop]}\n{dev}")
        ax.grid(True, which="both", alpha=0.3)
        if series:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

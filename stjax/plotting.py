"""Plots of per-joint time series (matplotlib, Agg backend; files written as PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_joint_series", "plot_series", "plot_envelope", "plot_distributions"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path, dpi):
    """Lay out ``fig``, write it to ``path`` (its folder created) and close it."""
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _finish_joint_axes(plt, fig, axes, path, title, dpi, legend_fontsize, legend_ncol):
    """The common end of a one-row-per-joint figure: legend on the top axis, time label on the bottom one, title,
    then :func:`_save`."""
    axes[0, 0].legend(fontsize=legend_fontsize, ncol=legend_ncol)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    _save(plt, fig, path, dpi)


def plot_joint_series(path, t, series: dict, *, ylabel: str, title: str, logy=False, styles=None):
    """One subplot per joint; ``series`` maps a label to an array ``(n_t, n_dof)`` (or a ``(t, y)`` pair)."""
    plt = _plt()
    first = next(iter(series.values()))
    n_dof = np.asarray(first[1] if isinstance(first, tuple) else first).shape[1]
    fig, axes = plt.subplots(n_dof, 1, figsize=(8, 1.9 * n_dof + 0.8), sharex=True, squeeze=False)
    styles = styles or {}
    for j, ax in enumerate(axes[:, 0]):
        for label, y in series.items():
            tt, yy = (y if isinstance(y, tuple) else (t, y))
            yy = np.asarray(yy)[:, j]
            (ax.semilogy if logy else ax.plot)(tt, np.abs(yy) if logy else yy, label=label, **styles.get(label, {}))
        ax.set_ylabel(f"joint {j + 1}\n{ylabel}", fontsize=8)
        ax.grid(alpha=0.3)
    _finish_joint_axes(plt, fig, axes, path, title, 110, 8, len(series))


def plot_series(path, t, series: dict, *, ylabel: str, title: str, logy=False):
    """A single axis; ``series`` maps a label to a 1-D array over ``t`` (or a ``(t, y)`` pair)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for label, y in series.items():
        tt, yy = (y if isinstance(y, tuple) else (t, y))
        (ax.semilogy if logy else ax.plot)(tt, np.asarray(yy), label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    _save(plt, fig, path, 110)


def plot_envelope(path, t, abs_error, *, title: str, ylabel: str = "|e| [rad]", quantiles=(0.05, 0.5, 0.95),
                  threshold=None):
    """Per joint: the quantile band of ``abs_error`` ``(n_realisations, n_t, n_dof)`` over the realisations
    (shaded between the outer quantiles, the middle one drawn), the worst realisation dotted, log scale."""
    plt = _plt()
    a = np.asarray(abs_error)
    lo, mid, hi = np.quantile(a, quantiles, axis=0)
    n_dof = a.shape[-1]
    fig, axes = plt.subplots(n_dof, 1, figsize=(8, 1.9 * n_dof + 0.8), sharex=True, squeeze=False)
    floor = 1e-12
    for j, ax in enumerate(axes[:, 0]):
        ax.fill_between(t, np.maximum(lo[:, j], floor), np.maximum(hi[:, j], floor), alpha=0.3,
                        label=f"q{int(quantiles[0] * 100):02d}-q{int(quantiles[-1] * 100)}")
        ax.semilogy(t, np.maximum(mid[:, j], floor), label=f"q{int(quantiles[1] * 100)}")
        ax.semilogy(t, np.maximum(a[:, :, j].max(0), floor), ":", color="k", lw=0.8, label="worst")
        if threshold is not None:
            ax.axhline(threshold, color="tab:red", lw=0.8, ls="--", label=f"{threshold:g}")
        ax.set_ylabel(f"joint {j + 1}\n{ylabel}", fontsize=8)
        ax.grid(alpha=0.3)
    _finish_joint_axes(plt, fig, axes, path, title, 100, 7, 4)


def plot_distributions(path, values, *, xlabel: str, title: str, threshold=None, bins=40):
    """One histogram per joint of ``values`` ``(n_realisations, n_dof)`` on a log-spaced axis."""
    plt = _plt()
    v = np.asarray(values, dtype=float)
    n_dof = v.shape[1]
    fig, axes = plt.subplots(1, n_dof, figsize=(2.6 * n_dof, 2.8), sharey=True, squeeze=False)
    finite = v[np.isfinite(v) & (v > 0)]
    lo, hi = (finite.min(), finite.max()) if finite.size else (1e-6, 1.0)
    edges = np.geomspace(lo * 0.9, hi * 1.1, bins + 1)
    for j, ax in enumerate(axes[0]):
        ax.hist(v[:, j][np.isfinite(v[:, j])], bins=edges)
        ax.set_xscale("log")
        if threshold is not None:
            ax.axvline(threshold, color="tab:red", lw=0.8, ls="--")
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("realisations")
    fig.suptitle(title, fontsize=10)
    _save(plt, fig, path, 100)

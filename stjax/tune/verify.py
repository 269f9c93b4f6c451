"""Held-out verification: designs re-simulated with the exact nonsmooth law on fresh realisations, and the
baselines every report carries (the paper's gains, the Levant-margin x slope hand grid).

The hand grid (Levant 1998's rule on the family's per-joint ``L_i`` times a margin ``m``): ``k1 = 1.5 sqrt(m L_i)``,
``k2 = 1.1 m L_i``, per joint, with one surface slope for all joints.
"""

from __future__ import annotations


import numpy as np

from ..stability import seeber_horn_2017
from .family import random_phase_disturbance
from ..papers import ARM_ST_K1, ARM_ST_K2, ARM_ST_SLOPE

__all__ = ["hand_grid", "paper_design", "certificate", "family_fn"]

HAND_MARGINS = (1.5, 2.0, 4.0, 8.0)
HAND_SLOPES = (2.9, 6.0, 10.0, 20.0, 40.0)


_FAMILY_FNS: dict = {}


def family_fn(n_dof: int):
    """``key -> disturbance`` of the random-phase family, one function object per ``n_dof``: the Monte Carlo
    compile cache is keyed by the function, so every held-out run in a process reuses one compiled chunk."""
    if n_dof not in _FAMILY_FNS:
        _FAMILY_FNS[n_dof] = lambda k: random_phase_disturbance(k, n_dof)
    return _FAMILY_FNS[n_dof]


def paper_design(n=4):
    """The arm paper's gains (k1 = 63, k2 = 1980, slope 2.9) for every joint."""
    return {"k1": np.full(n, ARM_ST_K1), "k2": np.full(n, ARM_ST_K2), "surface_slope": np.full(n, ARM_ST_SLOPE)}


def hand_grid(L, margins=HAND_MARGINS, slopes=HAND_SLOPES):
    """``[(m, slope, design), ...]`` of the Levant-margin x slope grid on the per-joint ``L``."""
    L = np.asarray(L, np.float64)
    return [(m, s, {"k1": 1.5 * np.sqrt(m * L), "k2": 1.1 * m * L, "surface_slope": np.full(L.shape, s)})
            for m in margins for s in slopes]


def certificate(design, L):
    """Per-joint Seeber-Horn certificate of a design for the bound ``L`` (per joint), with margins."""
    L = np.asarray(L, np.float64)
    k1, k2 = (np.broadcast_to(np.asarray(design[k], np.float64), L.shape) for k in ("k1", "k2"))
    ok = np.asarray(seeber_horn_2017(k1, k2, L))
    return {"seeber_horn": bool(ok.all()), "per_joint": ok.tolist(), "L": L.tolist(),
            "margins": {"k2_over_L_minus_1": (k2 / L - 1).tolist(),
                        "k1_over_sqrt_k2_plus_L_minus_1": (k1 / np.sqrt(k2 + L) - 1).tolist()}}

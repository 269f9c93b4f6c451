"""The implicit law's deadbeat branch on the exoskeleton's sampled surface, idealised:
``python -m experiments.exo_inner_branch --out results/exo_implicit_10ms/inner_branch.json``.

As ``experiments.implicit_bound.inner_branch_matrix`` does for the arm, one joint is taken as the chain that the
exact equivalent control of the fourth-order surface ``s = c1 e + c2 e' + c3 e'' + e'''`` leaves, with the torque
held over the sample: ``e'''' = u[k] - (c1 e' + c2 e'' + c3 e''')[k]`` inside it (no disturbance; the flexible joint's
own motion between samples, ``a(x)`` and ``b(x)`` changing under the held torque, is left out). With the deadbeat
branch ``u[k] = v[k] - 2 s[k] / T``, ``v[k+1] = v[k] - s[k] / T``, the exact sampled map of
``(e, e', e'', e''', v)`` is linear; its spectral radius says whether the branch is stable. Reads the designs of
``results/exo_implicit_10ms/compare.json``; also the triple-pole surface's threshold ``|p| T`` by bisection.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np


def chain_matrix(c, T):
    """The exact sampled map of ``(e, e', e'', e''', v)`` (module docstring) for ``c = (c1, c2, c3)``."""
    c1, c2, c3 = (float(x) for x in c)
    s = np.array([c1, c2, c3, 1.0, 0.0])
    a = np.array([0.0, 0.0, 0.0, 0.0, 1.0]) - 2.0 * s / T - np.array([0.0, c1, c2, c3, 0.0])  # the held e''''
    rows = []
    for k in range(4):  # e^(k) at the next sample: Taylor to e''' plus the held e''''
        r = np.zeros(5)
        for j in range(k, 4):
            r[j] += T ** (j - k) / math.factorial(j - k)
        rows.append(r + T ** (4 - k) / math.factorial(4 - k) * a)
    rows.append(np.array([0.0, 0.0, 0.0, 0.0, 1.0]) - s / T)
    return np.array(rows)


def radius(c, T):
    return float(np.abs(np.linalg.eigvals(chain_matrix(c, T))).max())


def triple_pole_threshold(T, lo=1e-3, hi=1.0):
    """``|p| T`` at which the triple pole ``p`` makes the branch's spectral radius 1 (bisection)."""
    c = lambda pt: np.poly([-pt / T] * 3)[1:][::-1]  # noqa: E731  (c1, c2, c3) of (x + |p|)^3
    for _ in range(60):
        m = 0.5 * (lo + hi)
        lo, hi = (m, hi) if radius(c(m), T) < 1.0 else (lo, m)
    return lo


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--compare", default="results/exo_implicit_10ms/compare.json")
    p.add_argument("--out", default="results/exo_implicit_10ms/inner_branch.json")
    args = p.parse_args(argv)
    cmp_ = json.loads(Path(args.compare).read_text())
    T = float(cmp_["Ts"])
    out = {"command": "python -m experiments.exo_inner_branch " + " ".join(argv if argv is not None else sys.argv[1:]),
           "T": T, "model": __doc__.split("\n\n")[1].replace("\n", " "),
           "triple_pole_threshold_pT": triple_pole_threshold(T), "designs": {}}
    designs = {"paper_c_125_75_15": np.array([[125.0] * 2, [75.0] * 2, [15.0] * 2])}
    for law, r in cmp_["tuning"].items():
        for d in ("tuned", "cma_es"):
            designs[f"{law}_{d}"] = np.asarray(r["designs"][d]["c"])
    for name, c in designs.items():
        out["designs"][name] = {"c": c.tolist(), "spectral_radius_per_joint": [radius(c[:, j], T) for j in range(2)]}
        print(name, [round(x, 3) for x in out["designs"][name]["spectral_radius_per_joint"]])
    print("triple-pole threshold |p| T =", out["triple_pole_threshold_pT"])
    Path(args.out).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

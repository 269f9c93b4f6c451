"""Held-out verification of arm super-twisting designs on fresh realisations of the random-phase family (public API
only): every design on the same realisations (``stjax.monte_carlo`` with one key: realisation i is
``fold_in(key, i)``, so a run with more realisations extends a smaller one with the same key), exact law, 19 s.

    python tuning/heldout.py --tuned results/tuning/arm_st_default/tuned.json --n 1024 \
        --out results/tuning/heldout_1024/heldout.json [--designs tuned paper initial cma_es hand]

Designs: the ``gains`` of ``--tuned``, and by name from its ``heldout.full`` section's designs: ``paper`` (63,
1980, 2.9), ``initial`` / ``cma_es`` / ``random_search`` (gains kept in the tuned.json's ``designs``), ``hand``
(the 20-point Levant-margin x slope grid on the family's worst-case L). Results are written after every design;
finished designs' chunks are kept under ``OUT_DIR/runs`` and reloaded by a rerun.
"""

import argparse
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import stjax  # noqa: E402
import stjax.tune as st  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--tuned", required=True)
    p.add_argument("--n", type=int, default=1024)
    p.add_argument("--out", required=True)
    p.add_argument("--designs", nargs="+", default=["tuned", "paper", "initial", "cma_es", "random_search", "hand"])
    args = p.parse_args()
    d = json.loads(Path(args.tuned).read_text())
    lim = float(d["torque_limit"])
    L = np.asarray(d["certificate"]["L"])
    seed = int(d["heldout"]["seed"])
    prob = st.preset("arm-st", {"torque_limit": lim})  # the problem (plant at the limit, family) the run tuned
    designs = {}
    for name in args.designs:
        if name == "tuned":
            designs["tuned"] = d["gains"]
        elif name == "paper":
            designs["paper"] = {"k1": 63.0, "k2": 1980.0, "surface_slope": 2.9}
        elif name == "hand":
            for s in (40.0, 20.0, 10.0, 6.0, 2.9):  # the steepest slopes first: they bound the tuned design
                for m in (1.5, 2.0, 4.0, 8.0):
                    designs[f"hand_m{m:g}_s{s:g}"] = {"k1": (1.5 * np.sqrt(m * L)).tolist(),
                                                      "k2": (1.1 * m * L).tolist(), "surface_slope": s}
        else:
            designs[name] = d["designs"][name]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res = json.loads(out.read_text()) if out.exists() else {}
    res.update({"command": "python tuning/heldout.py " + " ".join(f"--{k} {v}" if not isinstance(v, list) else
                                                                  f"--{k} " + " ".join(v) for k, v in vars(args).items()),
                "n": args.n, "seed": seed, "horizon_s": 19.0, "torque_limit": lim, "L": L.tolist(),
                "x64": True, "device": str(jax.devices()[0])})
    res.setdefault("designs", {})
    for name, g in designs.items():
        if name in res["designs"]:
            continue
        n4 = lambda v: np.broadcast_to(np.asarray(v, np.float64), (4,))  # noqa: E731
        met = st.evaluate(prob, {k: n4(v) for k, v in g.items()}, n=args.n, key=jax.random.PRNGKey(seed),
                          horizon=19.0, transient_s=5.0, backend="auto", out_dir=str(out.parent / "runs" / name))
        met["seeber_horn_per_joint"] = np.asarray(stjax.seeber_horn_2017(n4(g["k1"]), n4(g["k2"]), L)).tolist()
        met["gains"] = {k: n4(v).tolist() for k, v in g.items()}
        res["designs"][name] = met
        out.write_text(json.dumps(res, indent=1))
        print(f"{name:18s} mean {met['iae_mean']:.4g} p95 {met['iae_p95']:.4g} lost {met['n_lost']}/{met['n']} "
              f"chat {met['chattering_index']:.4g} peak {met['peak_torque']:.3g} ({met['wall_s']:.0f} s)", flush=True)


if __name__ == "__main__":
    main()

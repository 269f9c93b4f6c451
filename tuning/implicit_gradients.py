"""Pathwise gradients through the exact proper implicit super-twisting law (arm-ist) against finite differences, their
spread across realisations against the explicit law's (exact and smoothed), and a gradient tuner against CMA-ES.

    python tuning/implicit_gradients.py --part grad --out results/tuning/implicit_gradients \
        [--front results/tuning/implicit_vs_explicit_full/implicit_vs_explicit.json] [--batch 32] [--horizon 2]
    python tuning/implicit_gradients.py --part tune --out results/tuning/implicit_gradients [--seed S]
    python tuning/implicit_gradients.py --part plot --out results/tuning/implicit_gradients

``grad`` (``gradients.json``): for four designs -- the paper's gains (63, 1980, 2.9), the tuner's start (the hand-grid
point m = 2, slope 20), the arm-ist design tuned at
the recipe's chattering weight (0.02) and a mid-front one (0.32), both from the front JSON, and for the explicit law
also its own tuned design (w = 0.02 of the same front) -- the tuning objective
``J = log(aggregate(track)) + mean(cost)`` (the tuner's formula, the tracking-loss indicator left out as for every
pathwise estimate: it has no derivative) on the first ``--batch`` realisations of the held-out family (key 1000,
``fold_in(key, i)`` as :func:`stjax.tune.evaluate` draws them) over ``--horizon`` seconds, differentiated in the log
gains (``log k1, log k2, log slope`` per joint: one coordinate set that also holds the paper's gains, which lie
outside the presets' certified region). Per law and design: the forward-mode pathwise gradient of the exact loop
(:func:`stjax.tune.tuner.pathwise_objective_grad`, no smoothing) with its per-realisation rows, and central finite
differences of the same objective on the same realisations at several steps (all designs in one batched rollout);
for the explicit law also the pathwise gradient of the law smoothed at widths 0.05 and 0.005 (the tuner's annealing
range), compared with the finite differences of the exact objective. Per parameter: the mean of the rows, its
standard error ``std / sqrt(B)``, the relative standard error and the signal-to-noise ratio ``|mean| / se``.

``tune`` (``tuning.json``): on ``stjax.tune.preset("arm-ist")`` at the recipe's defaults (2 s rollouts, batches of 16,
w_chattering 0.02, the certified parameterisation, the same start), CMA-ES at the recipe's budget (60 generations x
13 x 16 = 12480 rollouts, as ``stjax tune`` runs it) against ``pathwise`` (Adam on the exact implicit law's pathwise
gradient: the arm-ist controller ignores the tuner's smoothing width, its input being continuous in sigma) and
``mixed`` (per-coordinate inverse-variance mix with the zeroth-order estimate), each within a third of CMA-ES's
rollouts, ``cma-es+pathwise`` and ``cma-es@2080+pathwise`` (pathwise with a smaller step from CMA-ES's mean after
3952 or 2080 rollouts, 4160 in all) and ``pathwise-small-step`` (that step from the start); the held-out objective (the tuner's formula with the tracking-loss term, 19 s, metrics after 5 s) of the
designs along each run on the first 64 held-out realisations, and of the final designs on all 256. ``plot``: the
figures ``gradients.png`` and ``tuning.png`` from the two JSON files. Needs pycma for the CMA-ES run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import stjax.tune as st  # noqa: E402
from stjax.tune.objective import objective_from_metrics  # noqa: E402
from stjax.tune.tuner import pathwise_objective_grad  # noqa: E402
from stjax.tune.verify import paper_design  # noqa: E402

LAWS = {"implicit": "arm-ist", "explicit": "arm-st"}
HS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)  # central-difference steps in log gains
WIDTHS = (0.05, 0.005)  # the tuner's smoothing range for the explicit law
FRONT = "results/tuning/implicit_vs_explicit_full/implicit_vs_explicit.json"
HELDOUT_SEED, HELDOUT_N, HELDOUT_H, HELDOUT_TR = 1000, 256, 19.0, 5.0
CURVE_N = 64  # held-out realisations per design along the runs (the first 64 of the 256)
GRADIENT_RUNS = ("pathwise", "mixed", "cma-es+pathwise", "cma-es@2080+pathwise", "pathwise-small-step")


def _save(path, res):
    res["load_avg"] = list(os.getloadavg())
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(path)


def _cmd():
    return "python " + " ".join(sys.argv)


# -- part grad ---------------------------------------------------------------------------------------------------------
def log_problem(law, horizon):
    """The preset's plant, task, family, law and objective with the log gains as raw coordinates (no constraint)."""
    base = st.preset(LAWS[law], {"train_horizon_s": float(horizon)})
    return st.TuningProblem(base.plant, base.task, base.family, base.controller,
                            {k: np.asarray(v) for k, v in paper_design().items()}, horizon=float(horizon),
                            dt=base.dt, objective=base.objective, name=f"{LAWS[law]}-log-gains",
                            **base.simulate_options)


def heldout_keys(n):
    k = jax.random.PRNGKey(HELDOUT_SEED)
    return jnp.stack([jax.random.fold_in(k, i) for i in range(n)])


def _fd_function(prob, P):
    """Central differences of the (lost-free) objective at every step of ``HS``, all ``2 P len(HS)`` designs in one
    batched rollout on the same realisations; returns ``(len(HS), P)`` and the objective at ``raw``."""
    E = np.concatenate([np.eye(P) * h for h in HS])  # (nh P, P)

    def fd(raw, keys):
        pts = jnp.concatenate([raw + E, raw - E, raw[None]])
        m, s = prob.rollouts(pts, keys)
        f = objective_from_metrics(m, s, prob.objective.weights, with_lost=False) + prob.objective.offset
        n = E.shape[0]
        d = (f[:n] - f[n:2 * n]) / (2 * jnp.asarray(np.repeat(HS, P)))
        return d.reshape(len(HS), P), f[-1]

    return jax.jit(fd)


def _stats(rows, fd):
    """Per-parameter mean, standard error, relative standard error and SNR of the rows; agreement with each FD."""
    rows = np.asarray(rows, np.float64)
    B = rows.shape[0]
    finite = np.all(np.isfinite(rows), 1)
    r = rows[finite]
    if len(r) < 2:  # the loop diverged on (almost) every realisation: no gradient to speak of
        return {"B": int(B), "nonfinite_rows": int(B - finite.sum()), "diverged": True}
    g = r.mean(0)
    se = r.std(0, ddof=1) / np.sqrt(len(r))
    rel = se / np.maximum(np.abs(g), 1e-300)
    out = {"B": int(B), "nonfinite_rows": int(B - finite.sum()), "mean": g.tolist(), "se": se.tolist(),
           "rel_se": rel.tolist(), "snr": (np.abs(g) / np.maximum(se, 1e-300)).tolist(),
           "rel_se_median": float(np.median(rel)), "snr_median": float(np.median(np.abs(g) / np.maximum(se, 1e-300))),
           "norm": float(np.linalg.norm(g)), "row_norm_median": float(np.median(np.linalg.norm(r, axis=1))),
           "row_norm_max": float(np.max(np.linalg.norm(r, axis=1)))}
    if fd is not None:
        out["vs_fd"] = []
        for h, f in zip(HS, np.asarray(fd)):
            cos = float(g @ f / max(np.linalg.norm(g) * np.linalg.norm(f), 1e-300))
            out["vs_fd"].append({"h": h, "cos": cos,
                                 "rel_err": float(np.linalg.norm(g - f) / max(np.linalg.norm(f), 1e-300)),
                                 "fd_norm": float(np.linalg.norm(f)),
                                 # per coordinate: |pathwise - FD| within 2 standard errors of the mean row
                                 "coords_within_2se": int(np.sum(np.abs(g - f) <= 2 * se))})
    return out


def _front_design(front, w, law="implicit"):
    for p in front["front"][law]:
        if p["w_chattering"] == w:
            return {k: np.asarray(v, np.float64) for k, v in p["gains"].items()}
    return None


def part_grad(args, out):
    path = out / "gradients.json"
    res = json.loads(path.read_text()) if path.exists() else {}
    res.setdefault("designs", {})
    res.update({"commands": res.get("commands", []) + [_cmd()], "horizon_s": args.horizon, "batch": args.batch,
                "hs": list(HS), "widths": list(WIDTHS), "coordinates": "log k1, log k2, log slope per joint "
                "(joints 1-4 each)", "objective": "the tuner's J on the batch, without the tracking-loss term "
                "(w_chattering 0.02, w_saturation 1, w_cvar 0.5 at alpha 0.9)",
                "realisations": f"fold_in(PRNGKey({HELDOUT_SEED}), i), i < {args.batch}"})
    keys = heldout_keys(args.batch)
    probs = {law: log_problem(law, args.horizon) for law in LAWS}
    P = probs["implicit"].raw0.shape[0]
    fds = {law: _fd_function(probs[law], P) for law in LAWS}
    pw = {law: jax.jit(lambda r, k, law=law: pathwise_objective_grad(probs[law], r, k, None)) for law in LAWS}
    pws = jax.jit(lambda r, k, w: pathwise_objective_grad(probs["explicit"], r, k, w))
    # (name, the front and weight it comes from (None: the paper's gains), the laws it is differentiated under): the
    # implicit designs under both laws, and the explicit law's own tuned design (an implicit design can sit outside
    # what the explicit loop tolerates: the implicit w = 0.02 design's slopes make it diverge)
    wanted = [("paper", None, None, tuple(LAWS)), ("start", "start", None, tuple(LAWS)),
              ("tuned_w0.02", "implicit", 0.02, tuple(LAWS)),
              ("mid_front_w0.32", "implicit", 0.32, tuple(LAWS)), ("explicit_tuned_w0.02", "explicit", 0.02,
                                                                   ("explicit",))]
    for name, src, w, laws in wanted:
        if name in res["designs"] and res["designs"][name].get("done"):
            continue
        design = None
        if src is None:
            design = paper_design()
        elif src == "start":  # the tuner's start: the hand-grid point (init_margin 2, init_slope 20) of the presets
            base = st.preset("arm-ist")
            design = base.params(base.raw0)
        while design is None:  # the front run may still be training this point
            front = json.loads(Path(args.front).read_text())
            design = _front_design(front, w, src)
            if design is None:
                print(f"waiting for the {src} w = {w} design in {args.front}", flush=True)
                time.sleep(60)
        raw = probs["implicit"].to_raw(design)
        d = res["designs"].get(name) or {}
        d.update(gains={k: np.asarray(v, np.float64).tolist() for k, v in design.items()}, raw=np.asarray(raw).tolist(),
                 source={None: "the paper", "start": "the presets' start (hand grid m = 2, slope 20)"}.get(
                     src, f"{args.front}, {src} w = {w}"))
        for law in laws:
            if law in d:  # finished in an earlier run
                continue
            t0 = time.perf_counter()
            fdv, f0 = jax.block_until_ready(fds[law](raw, keys))
            t_fd = time.perf_counter() - t0
            t0 = time.perf_counter()
            _, _, info = jax.block_until_ready(pw[law](raw, keys))
            t_pw = time.perf_counter() - t0
            e = {"objective": float(f0), "fd": np.asarray(fdv).tolist(), "wall_s_fd": t_fd,
                 "wall_s_pathwise": t_pw, "exact": _stats(info["rows"], fdv), "pathwise_objective": float(info["objective"])}
            if law == "explicit":
                for wd in WIDTHS:
                    t0 = time.perf_counter()
                    _, _, info_s = jax.block_until_ready(pws(raw, keys, jnp.asarray(wd)))
                    e[f"smoothed_{wd:g}"] = _stats(info_s["rows"], fdv) | {
                        "wall_s": time.perf_counter() - t0, "smoothed_objective": float(info_s["objective"])}
            d[law] = e
            ex = e["exact"]
            print(f"{name} {law}: J {f0:.4f}; exact pathwise: "
                  + ("diverged" if ex.get("diverged") else f"cos with FD {[round(v['cos'], 4) for v in ex['vs_fd']]}, "
                     f"median SNR {ex['snr_median']:.3g}") + f" (FD {t_fd:.0f} s, pathwise {t_pw:.0f} s)", flush=True)
            res["designs"][name] = d
            _save(path, res)
        d["done"] = True
        _save(path, res)


# -- part tune ---------------------------------------------------------------------------------------------------------
def _curve_points(hist, final_raw, gradient):
    """``[(rollouts, raw)]``: the design after each iteration with the rollouts spent to make it (gradient loops log
    the iterate an iteration starts from, CMA-ES its mean after the generation)."""
    pts = []
    for i, h in enumerate(hist):
        if gradient:
            raw = hist[i + 1]["raw"] if i + 1 < len(hist) else np.asarray(final_raw).tolist()
        else:
            raw = h["raw"]
        pts.append((int(h["rollouts"]), raw))
    return pts


def _pick(pts, n=8):
    """About ``n`` points spread in log rollouts, the last always."""
    if len(pts) <= n:
        return list(range(len(pts)))
    r = np.log([p[0] for p in pts])
    targets = np.linspace(r[0], r[-1], n)
    idx = sorted({int(np.argmin(np.abs(r - t))) for t in targets} | {len(pts) - 1})
    return idx


def part_tune(args, out):
    path = out / "tuning.json"
    res = json.loads(path.read_text()) if path.exists() else {}
    res.setdefault("runs", {})
    res["commands"] = res.get("commands", []) + [_cmd()]
    prob = st.preset("arm-ist")
    key = jax.random.PRNGKey(0)
    hkey = jax.random.PRNGKey(HELDOUT_SEED)
    base = {"batch": 16, "learning_rate": 0.25, "lr_final": 0.02, "refresh": 10}
    runs = {
        "pathwise": dict(method="pathwise", iterations=args.pw_iterations, key=key,
                         options={"learning_rate": 0.25, "lr_final": 0.02, "refresh": 10}),
        "cma-es": dict(method="cma-es", iterations=60, key=jax.random.fold_in(key, 7),
                       options={"popsize": 13, "sigma0": 0.3, "seed": 0, "refresh": 10}),
        "mixed": dict(method="mixed", iterations=args.mixed_iterations, key=key,
                      options={"learning_rate": 0.25, "lr_final": 0.02, "refresh": 10, "sigma": 0.1, "n_pairs": 6}),
        # pathwise as a refiner: from CMA-ES's mean after 19 generations (3952 rollouts), 13 steps of 16 with a
        # smaller step, 4160 rollouts in all (a third of CMA-ES's)
        "cma-es+pathwise": dict(method="pathwise", iterations=13, key=key, after=("cma-es", 3952),
                                options={"learning_rate": 0.05, "lr_final": 0.01, "refresh": 10}),
        # the same from CMA-ES's mean after 10 generations (2080 rollouts): 130 steps
        "cma-es@2080+pathwise": dict(method="pathwise", iterations=130, key=key, after=("cma-es", 2080),
                                     options={"learning_rate": 0.05, "lr_final": 0.01, "refresh": 10}),
        # pathwise from the start with the refiners' smaller step: 260 steps of 16 = 4160 rollouts
        "pathwise-small-step": dict(method="pathwise", iterations=260, key=key,
                                    options={"learning_rate": 0.05, "lr_final": 0.01, "refresh": 10}),
    }
    if args.seed:  # another training seed: the same runs under new names (the held-out keys stay the same)
        key = jax.random.PRNGKey(args.seed)
        runs = {f"{n}@seed{args.seed}": {**r, "key": jax.random.fold_in(key, 7) if r["method"] == "cma-es" else key,
                                          "options": {**r["options"], **({"seed": args.seed} if r["method"] == "cma-es"
                                                                         else {})},
                                          **({"after": (f"{r['after'][0]}@seed{args.seed}", r["after"][1])}
                                             if "after" in r else {})}
                for n, r in runs.items()}
        args.methods = [f"{n}@seed{args.seed}" for n in args.methods]
    res.update({"problem": "stjax.tune.preset('arm-ist') at the recipe's defaults (2 s rollouts, w_chattering 0.02)",
                "batch": base["batch"], "heldout": {"seed": HELDOUT_SEED, "n_final": HELDOUT_N, "n_curve": CURVE_N,
                                                    "horizon_s": HELDOUT_H, "transient_s": HELDOUT_TR}})
    for name in args.methods:
        r = runs[name]
        if name in res["runs"] and res["runs"][name].get("done"):
            continue
        t0 = time.perf_counter()
        offset, opts = 0, dict(r["options"])
        if "after" in r:  # start from another run's design after `offset` rollouts
            src, offset = r["after"]
            opts["raw0"] = jnp.asarray([h["raw"] for h in res["runs"][src]["history"] if h["rollouts"] == offset][0])
        tr = st.tune(prob, method=r["method"], iterations=int(r["iterations"]), batch=base["batch"], key=r["key"],
                     checkpoint=out / f"checkpoint_{name}.npz", progress="lines", **opts)
        hist = [{k: v for k, v in h.items() if k in ("iteration", "objective", "rollouts", "raw", "iae",
                                                      "chattering", "grad_norm", "dropped", "lost")}
                for h in tr.history]
        for h in hist:
            h["rollouts"] += offset
        res["runs"][name] = {"method": r["method"], "iterations": int(r["iterations"]), "options": r["options"],
                             "after": r.get("after"), "rollouts": int(tr.rollouts) + offset,
                             "wall_s": time.perf_counter() - t0,
                             "timings": tr.timings, "raw": tr.raw.tolist(),
                             "params": {k: np.asarray(v).tolist() for k, v in tr.params.items()},
                             "feasible": tr.feasible, "history": hist}
        _save(path, res)
        print(f"{name}: {tr.rollouts + offset} rollouts in {time.perf_counter() - t0:.0f} s", flush=True)
        # held out along the run (the first CURVE_N) and the final design (all HELDOUT_N)
        pts = _curve_points(hist, tr.raw, r["method"] != "cma-es")
        curve = [{"rollouts": offset, **_held(prob, opts.get("raw0", prob.raw0), CURVE_N, hkey)}]
        for i in _pick(pts):
            ro, raw = pts[i]
            curve.append({"rollouts": ro, **_held(prob, raw, CURVE_N, hkey)})
            res["runs"][name]["curve"] = curve
            _save(path, res)
        res["runs"][name]["final"] = _held(prob, tr.raw, HELDOUT_N, hkey)
        res["runs"][name]["done"] = True
        _save(path, res)
        print(f"{name}: held-out J {res['runs'][name]['final']['objective']:.4f}", flush=True)
    # the ZO-Adam design of the full front (w = 0.02, the recipe), held out on the same 256
    front = json.loads(Path(args.front).read_text()) if Path(args.front).exists() else None
    zo = _front_design(front, 0.02) if front else None
    if zo is not None and "zo-adam_front" not in res["runs"]:
        p = [q for q in front["front"]["implicit"] if q["w_chattering"] == 0.02][0]
        res["runs"]["zo-adam_front"] = {"method": "zo-adam", "rollouts": p["rollouts"],
                                        "source": f"{args.front}, implicit w = 0.02",
                                        "final": _held(prob, prob.to_raw(zo), HELDOUT_N, hkey)}
    summarise_tune(res)
    _save(path, res)


def _held(prob, raw, n, key):
    m = st.evaluate(prob, prob.params(raw), n=n, key=key, horizon=HELDOUT_H, transient_s=HELDOUT_TR, backend="auto")
    return {k: m[k] for k in ("objective", "iae_mean", "chattering_index", "lost_tracking_rate", "wall_s")}


def summarise_tune(res):
    runs = res["runs"]
    if "cma-es" not in runs or "final" not in runs["cma-es"]:
        return
    c = runs["cma-es"]
    target, budget = c["final"]["objective"], c["rollouts"] / 3
    s = {"cma_es_heldout_objective": target, "cma_es_rollouts": c["rollouts"], "one_third_budget": budget}
    for name in GRADIENT_RUNS:
        if name in runs and "final" in runs[name]:
            r = runs[name]
            s[name] = {"rollouts": r["rollouts"], "heldout_objective": r["final"]["objective"],
                       "within_one_third": r["rollouts"] <= budget,
                       "reaches_cma_es": r["final"]["objective"] <= target}
            # the first design along the run (held out on the first 64) at or below CMA-ES's curve end there
            cend = c.get("curve", [{}])[-1].get("objective")
            hit = [p["rollouts"] for p in r.get("curve", []) if cend is not None and p["objective"] <= cend]
            s[name]["first_rollouts_at_or_below_cma_es_end_on_curve_set"] = min(hit) if hit else None
    s["goal_met"] = any(s.get(n, {}).get("within_one_third") and s.get(n, {}).get("reaches_cma_es")
                        for n in GRADIENT_RUNS)
    # Per training seed (--seed): pathwise with the small step against CMA-ES at its full budget, both held out on
    # the same 256.
    seeds = sorted({int(n.split("@seed")[1]) for n in runs if "@seed" in n})
    s["per_seed"] = {}
    for sd in [0] + seeds:
        suf = f"@seed{sd}" if sd else ""
        cm, pw = runs.get("cma-es" + suf, {}), runs.get("pathwise-small-step" + suf, {})
        if "final" in cm and "final" in pw:
            s["per_seed"][str(sd)] = {"cma_es": cm["final"]["objective"], "cma_es_rollouts": cm["rollouts"],
                                      "pathwise_small_step": pw["final"]["objective"], "pathwise_rollouts": pw["rollouts"],
                                      "pathwise_reaches_cma_es": pw["final"]["objective"] <= cm["final"]["objective"],
                                      "within_one_third": pw["rollouts"] <= cm["rollouts"] / 3}
    res["summary"] = s


# -- plots -------------------------------------------------------------------------------------------------------------
NAMES = [f"{q}{j}" for q in ("k1_", "k2_", "slope_") for j in range(1, 5)]


def _diverged(stats):
    """Whether the rows say the loop diverged (all or almost all rows non-finite, or the finite ones overflowing)."""
    return bool(stats.get("diverged")) or not np.isfinite(stats.get("norm", np.inf))


def plot(out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = out / "gradients.json"
    if g.exists():
        res = json.loads(g.read_text())
        designs = [n for n, d in res["designs"].items() if d.get("done") or "explicit" in d]
        fig, axs = plt.subplots(2, max(len(designs), 1), figsize=(4.6 * max(len(designs), 1), 7.5), squeeze=False)
        for j, name in enumerate(designs):
            d = res["designs"][name]
            ax = axs[0, j]
            for law, key, c, lab in (("implicit", "exact", "C3", "implicit, exact"),
                                     ("explicit", "exact", "C0", "explicit, exact"),
                                     ("explicit", "smoothed_0.05", "C2", "explicit, smoothed 0.05"),
                                     ("explicit", "smoothed_0.005", "C1", "explicit, smoothed 0.005")):
                if law in d and "vs_fd" in d[law].get(key, {}) and not _diverged(d[law][key]):
                    v = d[law][key]["vs_fd"]
                    ax.plot([x["h"] for x in v], [x["cos"] for x in v], "o-", color=c, label=lab)
            if "explicit" in d and _diverged(d["explicit"]["exact"]):
                ax.annotate("explicit law at these gains: the loop diverges", (0.05, 0.05), xycoords="axes fraction",
                            fontsize=7, color="C0")
            ax.set_xscale("log")
            ax.set_ylim(-1.05, 1.05)
            ax.set_xlabel("central-difference step h (log gains)")
            ax.set_ylabel("cosine(pathwise, FD of the exact loop)")
            ax.set_title(name, fontsize=9)
            ax.axhline(0, color="0.7", lw=0.5)
            ax.legend(fontsize=6)
            ax = axs[1, j]
            x = np.arange(len(NAMES))
            for k, (law, key, c, lab) in enumerate((("implicit", "exact", "C3", "implicit, exact"),
                                                    ("explicit", "exact", "C0", "explicit, exact"),
                                                    ("explicit", "smoothed_0.005", "C1", "explicit, smoothed 0.005"))):
                if law in d and "snr" in d[law].get(key, {}) and not _diverged(d[law][key]):
                    ax.bar(x + 0.27 * (k - 1), np.maximum(d[law][key]["snr"], 1e-3), 0.27, color=c, label=lab)
            ax.set_yscale("log")
            ax.axhline(1, color="k", lw=0.6, ls=":")
            ax.set_xticks(x)
            ax.set_xticklabels(NAMES, rotation=90, fontsize=6)
            ax.set_ylabel(f"|mean row| / standard error (B = {res['batch']})")
            ax.legend(fontsize=6)
        fig.suptitle(f"pathwise gradients of J over {res['horizon_s']:g} s on {res['batch']} held-out realisations",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(out / "gradients.png", dpi=120)
        plt.close(fig)
    t = out / "tuning.json"
    if t.exists():
        res = json.loads(t.read_text())
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
        colors = {"cma-es": "C0", "pathwise": "C3", "mixed": "C2", "zo-adam_front": "C1", "cma-es+pathwise": "C4",
                  "cma-es@2080+pathwise": "C5", "pathwise-small-step": "C6"}
        for name, r in res["runs"].items():
            if "@seed" in name:  # other training seeds: in the summary (per_seed), not drawn
                continue
            c = colors.get(name, "k")
            if "history" in r:
                h = r["history"]
                a.plot([x["rollouts"] for x in h], [x["objective"] for x in h], lw=1, color=c,
                       label=f"{name} ({r['rollouts']} rollouts)")
            if "curve" in r:
                b.plot([max(p["rollouts"], 1) for p in r["curve"]], [p["objective"] for p in r["curve"]], "o-",
                       color=c, label=f"{name}: along the run (first {res['heldout']['n_curve']})")
            if "final" in r:
                b.plot(r["rollouts"], r["final"]["objective"], "*", ms=14, color=c,
                       label=f"{name}: final, {res['heldout']['n_final']} held out")
        s = res.get("summary")
        if s:
            b.axvline(s["one_third_budget"], color="0.5", ls=":", lw=1)
            b.annotate("1/3 of CMA-ES's rollouts", (s["one_third_budget"], b.get_ylim()[1]), fontsize=7,
                       rotation=90, va="top", ha="right", color="0.4")
        for ax in (a, b):
            ax.set_xscale("log")
            ax.set_xlabel("rollouts (one realisation x 2 s)")
            ax.legend(fontsize=6)
        a.set_ylabel("training objective (the iteration's batch)")
        b.set_ylabel("held-out objective J (19 s, lower is better)")
        fig.suptitle("arm-ist (exact implicit law): gradient tuners against CMA-ES", fontsize=9)
        fig.tight_layout()
        fig.savefig(out / "tuning.png", dpi=120)
        plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--part", choices=("grad", "tune", "plot"), required=True)
    p.add_argument("--front", default=FRONT)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--horizon", type=float, default=2.0)
    p.add_argument("--methods", nargs="+", default=["pathwise", "cma-es", "mixed"])
    p.add_argument("--pw-iterations", type=int, default=60)
    p.add_argument("--mixed-iterations", type=int, default=18)
    p.add_argument("--seed", type=int, default=0,
                   help="--part tune: the training seed (0: the runs as first recorded; s > 0: the same runs named "
                        "NAME@seedS, with PRNGKey(s) for the batches and CMA-ES's seed s)")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.part == "grad":
        part_grad(args, out)
    elif args.part == "tune":
        part_tune(args, out)
    plot(out)
    print(f"{args.part}: {time.perf_counter() - t0:.0f} s, load average {os.getloadavg()}", flush=True)


if __name__ == "__main__":
    main()

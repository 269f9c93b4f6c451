"""Pareto fronts of held-out mean IAE against the chattering index for the explicit (arm-st) and the proper implicit
(arm-ist) super-twisting laws, on the same held-out realisations of the random-phase family (2.5 N m, dt = Ts = 1 ms),
with each law's hand grid and the paper's point (issue 23, item 2).

    python tuning/implicit_vs_explicit.py --out results/tuning/implicit_vs_explicit \
        [--config tuning/F.toml] [--weights 0.005 0.01 0.02 0.04 0.08] [--heldout-n 64]

With the library (``stjax.tune``): each preset's problem (``stjax.tune.preset("arm-st" | "arm-ist", recipe)``, the
recipe = the presets' defaults with ``--config``'s keys and the scale options below), tuned once per chattering
weight (``problem.replace(objective=...)``: the weights are traced, so every point of a law's front runs its one
compiled objective) by the recipe's method and settings from the same start and key, each tuned design held out
(``stjax.tune.evaluate``) on the same realisations for both laws (key ``heldout_seed``, ``--heldout-n``
realisations, 19 s, metrics after 5 s); then the hand grid (Levant margin x slope, ``stjax.tune.verify.hand_grid``
on the family's per-joint worst-case L) and the paper's gains under each law. Writes ``OUT/implicit_vs_explicit.json``
after every point (a rerun resumes from the finished points) and ``OUT/implicit_vs_explicit.png``; the comparison
(``summary``): the explicit default (the explicit law tuned at the recipe's ``w_chattering``) against the implicit
front interpolated (log-log) at its mean IAE and at its chattering, and which explicit front points the implicit
front dominates.

The recipe's defaults are the full-size ones (60 iterations x 16 x 13 rollouts of 2 s); ``--small`` (the CPU scale
of docs/control_laws.md) trains 30 iterations x 8 realisations x 9 perturbations of 1 s instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import stjax.tune as st  # noqa: E402
from stjax.tune.cli import DEFAULTS, load_config  # noqa: E402
from stjax.tune.presets import ESTIMATOR_METHOD, _gradient_options  # noqa: E402
from stjax.tune.verify import hand_grid, paper_design  # noqa: E402

LAWS = {"explicit": "arm-st", "implicit": "arm-ist"}
SMALL = {"iterations": 30, "train_batch": 8, "n_pairs": 4, "train_horizon_s": 1.0}
KEYS = ("iae_mean", "iae_p95", "chattering_index", "lost_tracking_rate", "peak_torque", "saturation_fraction",
        "n_failed")


def _pareto(points):
    """The points no other point beats in both mean IAE and chattering, by chattering."""
    pts = sorted(points, key=lambda p: (p["chattering_index"], p["iae_mean"]))
    out, best = [], np.inf
    for p in pts:
        if p["iae_mean"] < best:
            out.append(p)
            best = p["iae_mean"]
    return out


def _interp(front, x_key, y_key, x):
    """``y`` of the front's log-log piecewise-linear interpolation at ``x`` (``None`` outside its range)."""
    pts = sorted(front, key=lambda p: p[x_key])
    xs = np.log([p[x_key] for p in pts])
    ys = np.log([p[y_key] for p in pts])
    lx = np.log(x)
    if len(pts) == 0 or lx < xs.min() - 1e-12 or lx > xs.max() + 1e-12:
        return None
    order = np.argsort(xs)
    return float(np.exp(np.interp(lx, xs[order], ys[order])))


def summary(res, w_default):
    fronts = {law: _pareto(res["front"][law]) for law in LAWS}
    exp_default = [p for p in res["front"]["explicit"] if p["w_chattering"] == w_default]
    out = {"w_default": w_default, "pareto_points": {law: [p["w_chattering"] for p in f] for law, f in fronts.items()}}
    if exp_default:
        e = exp_default[0]
        imp = res["front"]["implicit"]
        # The implicit front at the explicit default's IAE: log-log interpolation where the front spans that IAE,
        # else the least chattering of an implicit tuned point at that IAE or lower (the front there is at most
        # that: a point with a lower IAE also reaches this one); likewise the IAE at the default's chattering.
        chat_at = _interp(fronts["implicit"], "iae_mean", "chattering_index", e["iae_mean"])
        how_c = "log-log interpolation on the implicit front"
        if chat_at is None:
            ok = [i["chattering_index"] for i in imp if i["iae_mean"] <= e["iae_mean"]]
            chat_at = min(ok) if ok else None
            how_c = "least chattering of an implicit tuned point with a mean IAE at or below it (an upper bound)"
        iae_at = _interp(fronts["implicit"], "chattering_index", "iae_mean", e["chattering_index"])
        how_i = "log-log interpolation on the implicit front"
        if iae_at is None:
            ok = [i["iae_mean"] for i in imp if i["chattering_index"] <= e["chattering_index"]]
            iae_at = min(ok) if ok else None
            how_i = "least mean IAE of an implicit tuned point with a chattering index at or below it (an upper bound)"
        out["explicit_default"] = {k: e[k] for k in ("iae_mean", "chattering_index")}
        out["implicit_chattering_at_explicit_default_iae"] = chat_at
        out["implicit_chattering_at_explicit_default_iae_how"] = how_c
        out["chattering_ratio_implicit_over_explicit_at_default_iae"] = (
            None if chat_at is None else chat_at / e["chattering_index"])
        out["implicit_iae_at_explicit_default_chattering"] = iae_at
        out["implicit_iae_at_explicit_default_chattering_how"] = how_i
        out["iae_ratio_implicit_over_explicit_at_default_chattering"] = (
            None if iae_at is None else iae_at / e["iae_mean"])
        r = out["chattering_ratio_implicit_over_explicit_at_default_iae"]
        q = out["iae_ratio_implicit_over_explicit_at_default_chattering"]
        out["goal_one_third_met"] = (r is not None and r <= 1 / 3) or (q is not None and q <= 1 / 3)
    # dominance: an explicit front point is dominated if some implicit tuned point has both lower or equal
    dom = []
    for e in fronts["explicit"]:
        dom.append(any(i["iae_mean"] <= e["iae_mean"] and i["chattering_index"] <= e["chattering_index"]
                       for i in res["front"]["implicit"]))
    out["explicit_front_points_dominated_by_an_implicit_point"] = f"{sum(dom)} of {len(dom)}"
    out["implicit_front_dominates"] = bool(dom and all(dom))
    return out


def chattering_floor(prob, key, n, horizon, dt=1e-3):
    """The torque variation perfect tracking itself needs: per held-out realisation ``i`` (``fold_in(key, i)``, as
    ``stjax.tune.evaluate`` draws them) the total variation per second, summed over joints, of the torque that holds
    the arm on the reference against the disturbance, ``tau*(t) = ID(q*, qd*, qdd*) + F(t, q*, qd*)``, at the
    sampling period; ``{"mean", "min", "max", "tracking_torque_alone"}`` [N m/s]. No law that tracks can chatter
    much less."""
    import jax.numpy as jnp

    from stjax import inverse_dynamics, time_derivatives

    arm, task = prob.plant.arm, prob.task
    ts = jnp.arange(int(round(horizon / dt))) * dt
    r = jax.jit(jax.vmap(lambda t: time_derivatives(task, t, 2)))(ts)
    tau = jax.jit(jax.vmap(lambda a, b, c: inverse_dynamics(arm, a, b, c)))(r[:, 0], r[:, 1], r[:, 2])

    @jax.jit
    def tv(k):
        d = prob.family(k)
        full = tau + jax.vmap(lambda t, q, qd: d(t, q, qd))(ts, r[:, 0], r[:, 1])
        return jnp.abs(jnp.diff(full, axis=0)).sum() / horizon

    vals = np.array([float(tv(jax.random.fold_in(key, i))) for i in range(n)])
    return {"mean": float(vals.mean()), "min": float(vals.min()), "max": float(vals.max()),
            "tracking_torque_alone": float(np.abs(np.diff(np.asarray(tau), axis=0)).sum() / horizon),
            "what": "total variation per second of ID(q*, qd*, qdd*) + F(t, q*, qd*) along the reference, "
                    "summed over joints, over the held-out realisations"}


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    for law, c in (("explicit", "C0"), ("implicit", "C3")):
        hand = res["hand"][law]
        ax.plot([p["chattering_index"] for p in hand], [p["iae_mean"] for p in hand], "x", color=c, alpha=0.5,
                ms=5, label=f"hand grid, {law}")
        pp = res["paper"].get(law)
        if pp:
            ax.plot(pp["chattering_index"], pp["iae_mean"], "s", color=c, mfc="none", ms=8,
                    label=f"paper (63, 1980, 2.9), {law}")
        pts = sorted(res["front"][law], key=lambda p: p["chattering_index"])
        ax.plot([p["chattering_index"] for p in pts], [p["iae_mean"] for p in pts], "*-", color=c, ms=10,
                label=f"tuned, {law} ({'arm-st' if law == 'explicit' else 'arm-ist'}), one per weight")
        for p in pts:
            ax.annotate(f"{p['w_chattering']:g}", (p["chattering_index"], p["iae_mean"]), fontsize=6, color=c)
    fl = res.get("chattering_floor")
    if fl:
        ax.axvline(fl["mean"], color="0.5", ls=":", lw=1)
        ax.annotate("torque variation that tracking itself needs (mean)", (fl["mean"], ax.get_ylim()[1]),
                    fontsize=6, color="0.4", rotation=90, va="top", ha="right")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("chattering index [N m/s] (held out)")
    ax.set_ylabel("mean total IAE over 19 s [rad s] (held out)")
    h = res["heldout"]
    ax.set_title(f"explicit vs implicit super-twisting, {h['n']} held-out realisations x {h['horizon_s']:g} s, "
                 f"{res['torque_limit']:g} N m, dt = Ts = 1 ms ({res['scale']})", fontsize=8)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--config", default=None, help="TOML of recipe keys for both presets (arm-st's keys)")
    p.add_argument("--weights", type=float, nargs="+", default=[0.005, 0.01, 0.02, 0.04, 0.08])
    p.add_argument("--heldout-n", type=int, default=None, help="held-out realisations (default: the recipe's)")
    p.add_argument("--small", action="store_true", help=f"the small CPU scale: {SMALL}")
    p.add_argument("--no-hand", action="store_true", help="no hand grid")
    p.add_argument("--laws", nargs="+", choices=list(LAWS), default=list(LAWS),
                   help="the laws whose front points this invocation adds (a rerun adds to the JSON)")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    over = {}
    if args.config:
        over.update({k: v for k, v in load_config("arm-st", args.config).items() if k != "kind"})
    if args.small:
        over.update(SMALL)
    if args.heldout_n:
        over["heldout_n"] = int(args.heldout_n)
    cfgs = {law: {**load_config(name), **over} for law, name in LAWS.items()}
    probs = {law: st.preset(name, {k: v for k, v in over.items()}) for law, name in LAWS.items()}
    cfg = cfgs["explicit"]
    hn, hseed = int(cfg["heldout_n"]), int(cfg["heldout_seed"])
    hh, htr = float(cfg["heldout_horizon_s"]), float(cfg["heldout_transient_s"])
    hkey = jax.random.PRNGKey(hseed)
    jpath = out / "implicit_vs_explicit.json"
    res = json.loads(jpath.read_text()) if jpath.exists() else {}
    if res and (res.get("heldout", {}).get("n") != hn or res.get("recipe_overrides") != over):
        sys.exit(f"{jpath}: written with other settings; use another --out or delete it.")
    cmd = "python " + " ".join(sys.argv)
    res["commands"] = res.get("commands", [res["command"]] if "command" in res else []) + [cmd]
    res.pop("command", None)
    res.update({"issue": 23, "scale": "small CPU scale (--small)" if args.small else "the recipes' scale",
                "recipe_overrides": over, "torque_limit": float(cfg["torque_limit"]),
                "heldout": {"n": hn, "seed": hseed, "horizon_s": hh, "transient_s": htr,
                            "family": "random-phase (stjax.tune.family.random_phase_disturbance), the same "
                                      "realisations for both laws"},
                "method": ESTIMATOR_METHOD[cfg["estimator"]],
                "training": {k: cfg[k] for k in ("iterations", "train_batch", "n_pairs", "train_horizon_s", "seed",
                                                 "init_margin", "init_slope", "learning_rate", "lr_final",
                                                 "sigma")}})
    for k in ("front", "hand", "paper"):
        res.setdefault(k, {law: ([] if k != "paper" else None) for law in LAWS})
    t_start = time.perf_counter()

    def save():
        res["wall_s_this_run"] = time.perf_counter() - t_start
        res["load_avg"] = list(__import__("os").getloadavg())
        if all(res["front"][law] for law in LAWS):
            res["summary"] = summary(res, float(DEFAULTS["arm-st"]["w_chattering"]))
        jpath.write_text(json.dumps(res, indent=1))
        try:
            plot(res, out / "implicit_vs_explicit.png")
        except Exception as e:  # a figure must not lose the numbers
            res["plot_error"] = repr(e)
            jpath.write_text(json.dumps(res, indent=1))

    def held(law, params, name):
        t = st.evaluate(probs[law], params, n=hn, key=hkey, horizon=hh, transient_s=htr, backend="auto",
                        out_dir=str(out / law / name / "heldout"))
        return {k: t[k] for k in KEYS} | {"backend": t["backend"], "wall_s": t["wall_s"]}

    # the two laws' fronts, interleaved by weight (an interrupted run has points of both)
    for w in args.weights:
        for law in args.laws:
            if any(q["w_chattering"] == w for q in res["front"][law]):
                continue
            c, pr = cfgs[law], probs[law]
            pw = pr.replace(objective=pr.objective._replace(chattering=float(w)))
            r = st.tune(pw, method=ESTIMATOR_METHOD[c["estimator"]], iterations=int(c["iterations"]),
                        batch=int(c["train_batch"]), key=jax.random.PRNGKey(int(c["seed"])), progress=False,
                        **_gradient_options(c))
            t = held(law, r.params, f"w_{w:g}")
            res["front"][law].append({"w_chattering": w, **t, "gains": {k: np.asarray(v).tolist()
                                                                        for k, v in r.params.items()},
                                      "feasible": bool(r.feasible), "train_wall_s": r.wall_time_s,
                                      "train_compile_s": r.timings["total"]["compile_s"],
                                      "rollouts": int(r.rollouts)})
            print(f"{law:8s} w {w:g}: mean IAE {t['iae_mean']:.4g} chattering {t['chattering_index']:.4g} lost "
                  f"{t['lost_tracking_rate']:.4f}", flush=True)
            save()
    for law in args.laws:
        if res["paper"][law] is None:
            res["paper"][law] = held(law, paper_design(), "paper")
            save()
    if not args.no_hand:
        L = probs["explicit"].info["L"]
        for m, s, d in hand_grid(L, cfg["hand_margins"], cfg["hand_slopes"]):
            for law in args.laws:
                if any(q["m"] == m and q["slope"] == s for q in res["hand"][law]):
                    continue
                res["hand"][law].append({"m": m, "slope": s, **held(law, d, f"hand_m{m:g}_s{s:g}")})
                save()
    if "chattering_floor" not in res:
        res["chattering_floor"] = chattering_floor(probs["explicit"], hkey, hn, hh)
    save()
    print(json.dumps(res.get("summary"), indent=1))


if __name__ == "__main__":
    main()

"""``stjax tune arm-st | arm-cst | arm-ist | arm-cist | exo-istsmc | exo-ist | arm-pdplus --out DIR [--config F.toml]``.

arm-st: per-joint (k1, k2, surface slope) of the arm's super-twisting controller, tuned on the random-phase family
at the actuator limit, inside the Seeber-Horn region of the family's per-joint worst-case L (by construction);
arm-cst: the same for the conditioned super-twisting law at a tighter limit, with the plain law tuned beside it.
arm-ist, arm-cist: the same for the proper implicit super-twisting law (Seeber & Andritsch 2025; eq. 15's region is
the Seeber-Horn one) and its conditioned form (with the plain implicit law tuned beside it), at arm-st's and arm-cst's
limits.
Writes DIR/tuned.json, DIR/convergence.png, DIR/before_after.png, DIR/iae_distribution.png and a checkpoint
(DIR/checkpoint.npz) after every iteration: a rerun with the same DIR resumes (``--no-resume`` starts over); the
same seed gives the same result.
exo-istsmc: per-joint surface poles (Hurwitz by construction), k1, k2 and the exponent lam in (-1/2, 0) of the
exoskeleton's ISTSMC controller, tuned on the paper's case 4 with its case-2 actuator fault randomised (fault gain,
onset) plus small smooth torques (stjax.tune.exo).
exo-ist: the same problem for the STSMC (lam = -1/2) with the proper implicit law (kind = "ist") or the explicit one
(kind = "st"): poles, k1 and k2 per joint (stjax.tune.exo_ist_run).
arm-pdplus: per-joint (wn, zeta) of the arm paper's PD+ (kp = wn^2, kv = 2 zeta wn, positive by construction), tuned
on the random-phase family at the 2.5 N m limit in continuous time (RK4 at 0.25 ms; stjax.tune.pdplus); tuned.json
only, no figures.
"""

from __future__ import annotations

import json
import sys
import time
import tomllib
from pathlib import Path

from ..papers import ARM_TORQUE_LIMIT

TARGETS = ("arm-st", "arm-cst", "arm-ist", "arm-cist", "exo-istsmc", "exo-ist", "arm-pdplus")

_COMMON = {
    "seed": 0,
    "heldout_seed": 1000,
    "dt": 1e-3,
    "train_horizon_s": 2.0,
    "train_batch": 16,
    "iterations": 60,
    "estimator": "zo",
    "learning_rate": 0.25,  # Adam's step in the log-space raw coordinates (0.25: a 28 % change of a gain)
    "lr_final": 0.02,
    "sigma": 0.1,
    "n_pairs": 6,
    "zo_directions": "gaussian",  # or "orthogonal" (orthogonal-ES directions; stjax.tune.estimators.directions)
    "refresh": 10,  # iterations (CMA-ES: generations) on one training batch
    "cma_sigma0": 0.3,
    "rs_radius": 3.0,  # random search box half-width in log space (slopes 20 e^{+-3}: 1 to 400)
    "family": "random-phase",  # or "overload": plus one load pulse beyond the limit (docs/windup.md)
    "window_grace_s": 2.0,  # family "overload": lost tracking excused until this long after the pulse [s]
    "init_margin": 2.0,  # the hand-grid point the tuner starts from (Levant margin m, slope)
    "init_slope": 20.0,
    "w_chattering": 0.02,  # per N m/s, against the log of the tracking aggregate (docs/tuning.md)
    "w_saturation": 1.0,
    "w_lost": 1.0,
    "w_cvar": 0.5,
    "cvar_alpha": 0.9,
    "heldout_n": 256,  # tuning/arm_st_full.toml: 4096 (the issue's >= 1000; on a GPU)
    "heldout_horizon_s": 19.0,
    "heldout_transient_s": 5.0,  # held-out metrics "after the transient" and the tracking-loss flag start here
    "L_samples": 0,  # extra sampled L over this many draws (0: the exact worst case only)
    "baselines": True,  # CMA-ES and random search
    "baseline_budget_factor": 1.0,  # their rollouts = this x the tuner's
    "extra_cma_factor": 0.0,  # > 0: CMA-ES also with this x the tuner's rollouts (3: "a third of CMA-ES's")
    "hand_grid": True,
    "plots": True,  # the figures (false: tuned.json only)
    "hand_margins": [1.5, 2.0, 4.0, 8.0],  # the hand grid every report carries (Levant margin m x slope)
    "hand_slopes": [2.9, 6.0, 10.0, 20.0, 40.0],
    "scale": "auto",  # "auto" (gpu where jax.default_backend() is a GPU), "cpu" or "gpu"
    "gpu_train_batch": 1024,  # at the GPU scale: realisations per design and iteration (at least)
    "gpu_heldout_n": 65536,  # at the GPU scale: held-out realisations per design (at least)
}
# exo-istsmc: sized for a few minutes on 2 CPU cores (docs/tuning.md, "Exoskeleton"); tuning/exo_istsmc.toml is
# the larger run.
_EXO = {
    "seed": 0,
    "heldout_seed": 1000,
    "dt": 1e-3,  # plant RK4 step [s]
    "Ts": 0.01,  # controller period (the paper's Table 1) [s]
    "transient_s": 1.0,  # lost tracking: |e| > 0.1 rad on a joint after this time
    "train_horizon_s": 3.0,
    "train_batch": 8,
    "train_fault_onset_s": [1.2, 2.0],
    "iterations": 36,
    "estimator": "zo",
    "learning_rate": 0.25,
    "lr_final": 0.02,
    "sigma": 0.1,
    "n_pairs": 6,
    "refresh": 8,
    "cma_sigma0": 0.3,
    "rs_radius": 1.5,  # random search box half-width in raw coordinates (gains and poles x e^{+-1.5})
    "fault_gain": [1.0, 1.5],  # joint 2's actuator gain after the fault (case 2: 1.5)
    "sines_bound": [0.01, 0.1],  # bounds on |w1| (link side, unmatched), |w2| (motor side) [N m]
    "sines_terms": 3,
    "sines_omega": [0.5, 5.0],
    "torque_limit": 0.0,  # [N m]; 0: none (the paper names no limit)
    "w_chattering": 0.01,  # per N m/s, against the log of the tracking aggregate
    "w_saturation": 1.0,
    "w_lost": 1.0,
    "w_cvar": 0.5,
    "cvar_alpha": 0.9,
    "heldout_n": 64,
    "heldout_horizon_s": 15.0,  # the paper's cases 2-4
    "heldout_fault_onset_s": [4.0, 8.0],  # case 2's 5.9 s inside
    "baselines": True,
    "baseline_budget_factor": 1.0,
    "extra_cma_factor": 0.0,
    "hand_grid": True,
    "hand_margins": [0.5, 1.0, 3.0],  # Levant's gains for m L (L of the case-2 fault)
    "hand_pole_scales": [0.5, 1.0, 2.0],  # x the default's triple pole at -5
    "case2_runs": True,  # the paper's case 2 itself for paper / default / tuned (and the before/after figure)
    "plots": True,
    "scale": "auto",  # the general engine only (no kernel for the exoskeleton yet): modest GPU sizes
    "gpu_train_batch": 256,
    "gpu_heldout_n": 4096,
}
# arm-pdplus: continuous-time PD+ with RK4 at 0.25 ms (stjax.tune.pdplus) costs 4x the arm's 1 ms rollout, so the
# defaults are small (a few minutes on 2 CPU cores; docs/tuning.md, "Arm PD+"); tuning/arm_pdplus.toml is larger.
_PDPLUS = {
    "seed": 0,
    "heldout_seed": 1000,
    "torque_limit": ARM_TORQUE_LIMIT,  # [N m] the arm paper's actuator limit
    "dt": 2.5e-4,  # RK4 step of the continuous PD+ loop [s]
    "train_horizon_s": 1.5,
    "transient_s": 0.75,  # lost tracking: |e| > bound on a joint after this time (training rollouts)
    "train_batch": 4,
    "iterations": 10,
    "estimator": "zo",  # the only one implemented for PD+
    "learning_rate": 0.25,  # Adam's step in the raw (logit) coordinates
    "lr_final": 0.02,
    "sigma": 0.1,
    "n_pairs": 2,
    "refresh": 5,
    "cma_sigma0": 0.3,
    "rs_radius": 1.5,  # random search box half-width in raw coordinates
    "w_chattering": 0.02,
    "w_saturation": 1.0,
    "w_lost": 1.0,
    "w_cvar": 0.5,
    "cvar_alpha": 0.9,
    "heldout_n": 16,
    "heldout_horizon_s": 4.0,
    "heldout_transient_s": 2.0,
    "baselines": True,
    "baseline_budget_factor": 1.0,
    "hand_grid": True,
    "hand_wn_scales": [1.0, 1.5],  # x the paper's wn
    "hand_zetas": [0.4, 0.7],  # one damping ratio for every joint
    "scale": "auto",  # continuous-time PD+ runs on the general engine: modest GPU sizes
    "gpu_train_batch": 256,
    "gpu_heldout_n": 4096,
}
DEFAULTS = {
    "arm-st": {**_COMMON, "torque_limit": ARM_TORQUE_LIMIT, "kind": "st"},
    # 1.6 N m: the tightest limit (in steps of 0.05) that leaves the tracking torque plus the disturbance bound
    # inside it on every joint (joint 2: 0.72 + 0.8 N m, margin 0.08); docs/tuning.md, "The arm-cst limit study".
    "arm-cst": {**_COMMON, "torque_limit": 1.6, "kind": "cst"},
    # The implicit law (Seeber & Andritsch 2025) and its conditioned form, with arm-st's and arm-cst's recipes.
    "arm-ist": {**_COMMON, "torque_limit": ARM_TORQUE_LIMIT, "kind": "ist"},
    "arm-cist": {**_COMMON, "torque_limit": 1.6, "kind": "cist"},
    "exo-istsmc": _EXO,
    # The exoskeleton's STSMC (lam = -1/2) on exo-istsmc's recipe: the implicit law, or the explicit one (kind = "st").
    "exo-ist": {**_EXO, "kind": "ist"},
    "arm-pdplus": _PDPLUS,
}


def add_arguments(p):
    p.add_argument("target", choices=TARGETS, help="what to tune")
    p.add_argument("--out", default=None, help="output folder (required unless --print-config)")
    p.add_argument("--print-config", action="store_true",
                   help="write the target's default configuration, every key commented, and exit")
    p.add_argument("--config", default=None, help="TOML file overriding the embedded defaults")
    p.add_argument("--no-resume", action="store_true", help="ignore a checkpoint in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress output (the same as --progress none)")
    p.add_argument("--progress", choices=("bar", "lines", "none"), default=None,
                   help="progress bars (default on a terminal), plain lines (default otherwise: ~every 10 %%) or none")
    p.add_argument("--compile-cache", default=None, metavar="DIR|off",
                   help="JAX's persistent compilation cache (default: $STJAX_COMPILE_CACHE or ~/.cache/stjax/xla)")


def load_config(target, path=None) -> dict:
    if target not in DEFAULTS:
        raise ValueError(f"target {target!r} is not implemented yet; available: {', '.join(sorted(DEFAULTS))}")
    cfg = dict(DEFAULTS[target])
    if path:
        try:
            extra = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ValueError(f"--config {path}: no such file") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise ValueError(f"--config {path}: not valid TOML ({e})") from None
        extra = extra.get(target, extra)
        unknown = sorted(set(extra) - set(cfg))
        if unknown:
            raise ValueError(f"--config {path}: unknown keys {unknown}; allowed: {', '.join(sorted(cfg))}")
        cfg.update(extra)
    from .config_rules import check_config

    check_config(target, cfg)  # type, range and relations of every key, one line naming the first bad one
    return cfg


def compile_cache(where) -> str | None:
    """Switch on JAX's persistent compilation cache in ``where`` (``"off"``: not at all; ``None``: the environment's
    ``STJAX_COMPILE_CACHE`` or ``~/.cache/stjax/xla``); returns the folder used."""
    import os

    import jax

    where = where or os.environ.get("STJAX_COMPILE_CACHE") or str(Path.home() / ".cache" / "stjax" / "xla")
    if where == "off":
        return None
    Path(where).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return where


def cpu_device_per_core() -> int | None:
    """Before JAX's back ends start: one host device per CPU core (``XLA_FLAGS``
    ``--xla_force_host_platform_device_count``), so that the tuner's batches and ``monte_carlo``'s chunks are split
    over the cores (``shard_map``) on a machine without an accelerator; nothing if the flag is set already or the
    back ends are running. Returns the count set."""
    import os

    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags or xla_bridge.backends_are_initialized():
        return None
    n = max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return n


def cli_main(args) -> int:
    from .presets import run_preset

    if getattr(args, "print_config", False):
        from .config_rules import default_toml

        print(default_toml(args.target), end="")
        return 0
    cfg = load_config(args.target, args.config)
    cpu_device_per_core()
    cache = compile_cache(getattr(args, "compile_cache", "off"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = "none" if args.no_progress else (getattr(args, "progress", None) or True)
    t0 = time.perf_counter()
    result = run_preset(args.target, cfg, out, resume=not args.no_resume, progress=progress)
    result["wall_time_s"] = time.perf_counter() - t0
    result["timings"]["compile_cache"] = cache
    tmp = out / "tuned.json.tmp"  # replaced atomically: an interruption leaves no partial tuned.json
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(out / "tuned.json")
    print(f"stjax tune {args.target}: wrote {out / 'tuned.json'} ({result['wall_time_s']:.0f} s)")
    cmp = result.get("tuner_vs_baselines") or {}
    for b in cmp.get("beaten_by", []):
        print(f"stjax tune {args.target}: note: {b} at the tuner's rollouts did better on the held-out set "
              f"(J = {cmp['baselines'][b]:.4g} against the tuner's {cmp['tuned']:.4g}); its gains are "
              f"tuned.json's designs.{b}", file=sys.stderr)
    return 0

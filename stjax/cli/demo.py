"""``stjax demo --out DIR``: the main job, a small but real end-to-end run with an embedded default configuration.

Stages (one progress line each, with the elapsed time, on stderr):
  arm          the arm paper's PD+ against super-twisting at a short horizon, and the ST gains' certificate;
  monte_carlo  >= 1000 realisations of the random-phase family F = -A cos(2t + 0.5q + 0.2qd + phi) through
               stjax.monte_carlo: IAE distributions, the error envelope, the tracking-loss rate, and a realisation
               that lost tracking drawn beside one that tracks;
  tuning       a short `stjax tune arm-st` run: the tuned gains' certificate, and the paper's gains against the
               tuned ones on the same held-out realisations (IAE, tracking-loss rate, chattering);
  exo          the exoskeleton paper's case 4 (ISTSMC, STSMC beside it).
The arm is drawn following the task (an animated GIF and a still PNG).

Writes DIR/report.html (self-contained: figures embedded, every number's meaning in a sentence), DIR/demo.json
(every stage's numbers and the configuration), DIR/tables/*.json (one per table), the figures as PNG and
DIR/config.toml (the configuration used). Everything is written into DIR.partial and moved to DIR at the end (a
previous DIR is kept as DIR.prev): an interrupted run leaves DIR as it was.

The stages are independent: with --jobs N (default: 2, or 1 on a one-core machine) they run in N worker processes
at once, the longest first. Most of their time is XLA compilation, which is single-threaded, so two workers on two
cores take about half the time of one; --jobs 1 runs them one after the other in this process.

--progress bar|lines|none: progress bars (the default when stderr is a terminal), plain lines (the default otherwise:
one per stage step, and about every 10 % of a long loop; with several workers bars become lines), or nothing.

--config FILE (TOML, or JSON with the same tables) overrides keys of the default; `stjax demo --print-config`
writes the default with comments (reference: docs/config.md). The file is validated completely before anything
runs.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

from ._common import CliError, Progress, add_progress_argument, check_output_folder, output_folder, positive_int

# Relative cost of the stages at the default scale (measured: tuning > monte_carlo > arm >> exo): with several
# workers the longest start first, so that the last to finish is a short one.
_COST_ORDER = ("tuning", "monte_carlo", "arm", "exo")

HELP = ("the main job: arm PD+ vs ST, a 1000-realisation Monte Carlo, a short gain tuning, exoskeleton case 4 "
        "-> report.html")


def add_arguments(p):
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.add_argument("--config", default=None, help="TOML (or .json) file overriding keys of the embedded default")
    p.add_argument("--jobs", type=positive_int, default=None,
                   help="stages run in this many worker processes at once (default: 2, 1 on a one-core machine); "
                        "1: one after the other in this process")
    p.add_argument("--print-config", action="store_true",
                   help="print the default configuration as commented TOML and exit")
    add_progress_argument(p)


def check_arguments(args):
    from .demo_config import default_toml, load_config

    if args.print_config:
        sys.stdout.write(default_toml())
        return 0
    if args.float32:
        raise CliError("--float32: the demo computes in float64 (its exoskeleton stage inverts a flat output with "
                       "b ~ 1e4); allowed: no --float32")
    args.cfg = load_config(args.config)
    check_output_folder(args.out)
    from .._progress import progress_mode

    args.progress = progress_mode(args.progress)


def _to_toml(cfg) -> str:
    from .demo_config import _toml_value

    return "\n".join(f"[{t}]\n" + "\n".join(f"{k} = {_toml_value(v)}" for k, v in table.items()) + "\n"
                     for t, table in cfg.items())


def scale(cfg) -> dict:
    """The scale of each stage in words (written into demo.json and the report)."""
    a, mc, tu, x = cfg["arm"], cfg["monte_carlo"], cfg["tuning"], cfg["exo"]
    per_it = (2 * tu["n_pairs"] + 1) * tu["train_batch"]
    return {
        "arm": f"PD+ and ST, one run each, the first {a['horizon_s']:g} s of the 19 s task, dt = {a['dt']:g} s",
        "monte_carlo": f"{mc['realisations']} realisations x {mc['horizon_s']:g} s at dt = {a['dt']:g} s "
                       f"({mc['envelope_realisations']} of them re-simulated with trajectories for the envelope)",
        "tuning": (f"{tu['iterations']} iterations x {per_it} rollouts of {tu['train_horizon_s']:g} s, then 3 "
                   f"designs x {tu['heldout_n']} held-out realisations x {tu['heldout_horizon_s']:g} s")
        if tu["enabled"] else "off",
        "exo": f"STSMC and ISTSMC, {x['horizon_s']:g} s" if x["enabled"] else "off",
    }


def _worker_init():
    import jax

    jax.config.update("jax_enable_x64", True)  # the demo computes in float64 (check_arguments refuses --float32)


def _worker_stage(name, cfg, out, i, n, t0_wall, mode="lines"):
    """One stage in a worker process; its progress lines go to the inherited stderr, timed from the run's start."""
    from pathlib import Path

    from .demo_stages import STAGES

    def say(text):
        if mode == "none":
            return
        print(f"[{time.time() - t0_wall:7.1f} s] {text}", file=sys.stderr, flush=True)

    t, c = time.perf_counter(), time.process_time()
    say(f"[{i}/{n}] {name} ...")
    res = STAGES[name][0](cfg, Path(out), say, mode)
    wall = time.perf_counter() - t
    say(f"[{i}/{n}] {name} done in {wall:.1f} s")
    return res, round(wall, 2), round(os.getloadavg()[0], 2), round(time.process_time() - c, 2)


def _run_stages(stages, cfg, tmp, progress, jobs, mode="lines"):
    """``{name: (StageResult, wall_s, load_1min_at_end, cpu_s)}``; in ``jobs`` spawned worker processes when
    ``jobs > 1``. ``cpu_s`` is the CPU time of the stage's process (all its threads) during the stage: unlike the
    wall time it does not grow when other jobs share the machine. ``mode``: the progress inside a stage
    (:mod:`stjax._progress`); with several workers a bar becomes lines (bars of two processes on one terminal
    would overwrite each other)."""
    if jobs > 1 and mode == "bar":
        mode = "lines"
    index = {name: i + 1 for i, name in enumerate(stages)}
    t0_wall = time.time() - progress.elapsed
    if jobs == 1:
        out = {}
        for name, fn in stages.items():
            t, c = time.perf_counter(), time.process_time()
            with progress.stage(name):
                res = fn(cfg, tmp, progress.say, mode)
            out[name] = (res, round(time.perf_counter() - t, 2), round(os.getloadavg()[0], 2),
                         round(time.process_time() - c, 2))
        return out
    import multiprocessing as mp

    order = sorted(stages, key=lambda s: _COST_ORDER.index(s) if s in _COST_ORDER else -1)
    pool = mp.get_context("spawn").Pool(min(jobs, len(stages)), initializer=_worker_init)
    try:
        pending = {name: pool.apply_async(_worker_stage, (name, cfg, str(tmp), index[name], len(stages), t0_wall,
                                                          mode))
                   for name in order}
        out = {name: pending[name].get() for name in stages}
        pool.close()
    except BaseException:  # Ctrl-C or a failed stage: stop the other workers now, not after their stages
        pool.terminate()
        raise
    finally:
        pool.join()
    return out


def cli_main(args) -> int:
    from . import _html
    from .demo_config import check_task_reachable
    from .demo_stages import NOT_YET, STAGES

    cfg = args.cfg
    check_task_reachable(cfg, src=f"--config {args.config}" if args.config else "config")
    stages = {name: fn for name, (fn, enabled) in STAGES.items() if enabled(cfg)}
    progress = Progress(len(stages), prog="stjax demo", quiet=args.progress == "none")
    load0 = os.getloadavg()
    jobs = args.jobs or min(2, os.cpu_count() or 1)
    with output_folder(args.out, prog="stjax demo") as tmp:
        (tmp / "config.toml").write_text(_to_toml(cfg))
        if jobs > 1:
            progress.say(f"{len(stages)} stages in {min(jobs, len(stages))} worker processes (--jobs 1: one after "
                         f"the other)")
        done = _run_stages(stages, cfg, tmp, progress, jobs, args.progress)
        results = {n: done[n][0] for n in stages}
        walls = {n: done[n][1] for n in stages}
        loads = {n: done[n][2] for n in stages}
        cpus = {n: done[n][3] for n in stages}
        wall = progress.elapsed
        env = {"wall_s": round(wall, 2), "jobs": jobs, "stage_wall_s": walls, "stage_cpu_s": cpus, "stage_end_load_average_1min": loads,
               "cpu_count": os.cpu_count(),
               "load_average_1_5_15_at_start": [round(v, 2) for v in load0],
               "load_average_1_5_15_at_end": [round(v, 2) for v in os.getloadavg()],
               "python": platform.python_version(), "machine": platform.machine()}
        summary = {"config": cfg, "scale": scale(cfg), "stages": {n: {"title": r.title, "summary": r.summary, **r.data}
                                             for n, r in results.items()},
                   "not_yet_in_this_version": NOT_YET, "run": env}
        (tmp / "demo.json").write_text(json.dumps(summary, indent=1))
        _html.write_tables(tmp, results)
        busy = (" (above the core count: other jobs shared the machine and the times are longer than alone)"
                if max(load0[0], os.getloadavg()[0]) > (os.cpu_count() or 1) else "")
        intro = (f"<p>Command: <code>stjax demo --out {args.out}"
                 f"{' --config ' + str(args.config) if args.config else ''}</code>. Wall time {wall:.1f} s "
                 f"(compilation included) on {os.cpu_count()} CPU cores, {jobs} stage"
                 f"{'s' if jobs > 1 else ''} at a time; load average {load0[0]:.2f} at the start "
                 f"and {os.getloadavg()[0]:.2f} at the end{busy}. Float64. Scale: "
                 f"{'; '.join(f'{k}: {v}' for k, v in scale(cfg).items())}. The configuration used is in "
                 f"<code>config.toml</code>; every number below is also in <code>demo.json</code>.</p>")
        footer = (f"<p><small>Stages, wall times [s], CPU times of their processes [s] and the 1-minute load "
                  f"average at each stage's end: "
                  f"{', '.join(f'{k} {v:.1f} (CPU {cpus[k]:.1f}, load {loads[k]:.1f})' for k, v in walls.items())}."
                  f"</small></p>")
        _html.write_report(tmp, "stjax demo: super-twisting control of the arm paper's arm and the exoskeleton",
                           intro, results, NOT_YET, footer)
    for r in results.values():
        print(f"{r.title}: {r.summary}")
    print(f"wrote {args.out}/report.html (and demo.json, tables/, figures) in {wall:.1f} s")
    return 0

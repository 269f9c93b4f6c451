"""``stjax reproduce arm|exo --out DIR``: reproduce a source paper's simulations.

arm: Ibarra et al. 2022 — PD+ and super-twisting on the 19 s task (metrics.json, report.md with Table 2 beside
     the paper's, Figs. 11-19); about 2 minutes on 2 cores.
exo: Zhang, Zhang & Sun 2023 — cases 1-4 with PID, STSMC, ISTSMC (metrics.json, report.md, Figs. 3-7); about
     1 minute; float64 only.

--progress bar|lines|none: the reproduction's steps are plain lines on stderr in both bar and lines mode (its
steps are single compiled runs, with no count to draw a bar over); none: no lines.

The output is written into DIR.partial and moved to DIR when complete (a previous DIR is kept as DIR.prev).
"""

from __future__ import annotations

from ._common import CliError, Progress, add_progress_argument, check_output_folder, output_folder, positive_float

HELP = "reproduce a paper: `stjax reproduce arm|exo --out DIR`"
_PAPERS = ("arm", "exo")


def add_arguments(p):
    p.add_argument("paper", choices=_PAPERS, help="arm: Ibarra et al. 2022; exo: Zhang, Zhang & Sun 2023")
    p.add_argument("--out", required=True, help="output folder (metrics.json, report.md, figures)")
    p.add_argument("--horizon", type=positive_float, default=None,
                   help="arm only: shorten the 19 s task to this many seconds (default: the paper's 19 s)")
    add_progress_argument(p)


def check_arguments(args):
    from .._progress import progress_mode

    check_output_folder(args.out)
    args.progress = progress_mode(args.progress)
    if args.paper == "exo" and args.float32:
        raise CliError("--float32: the exoskeleton reproduction needs float64 (the flat-output inversion, "
                       "b ~ 1e4, loses the tracking error in float32); allowed: no --float32")
    if args.paper == "exo" and args.horizon is not None:
        raise CliError(f"--horizon {args.horizon:g}: only `stjax reproduce arm` takes a horizon")


def cli_main(args) -> int:
    from .. import reproduce

    progress = Progress(1, prog=f"stjax reproduce {args.paper}", quiet=args.progress == "none")
    with output_folder(args.out, prog=f"stjax reproduce {args.paper}") as tmp:
        if args.paper == "arm":
            kw = {} if args.horizon is None else {"horizon": args.horizon}
            metrics = reproduce.reproduce_arm(tmp, log=progress.say, label=args.out, **kw)
            lines = reproduce.arm.summary_lines(metrics)
        else:
            metrics = reproduce.reproduce_exo(tmp, log=progress.say, label=args.out)
            lines = reproduce.exo.summary_lines(metrics)
    print(f"{args.paper} reproduction written to {args.out} in {progress.elapsed:.1f} s")
    print("\n".join(lines))
    return 0

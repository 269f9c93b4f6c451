"""``stjax tune arm-st | arm-cst | arm-ist | arm-cist | exo-istsmc | exo-ist | arm-pdplus --out DIR [--config F.toml]``:
automatic gain tuning (each target is a preset of the library, ``stjax.tune.preset(NAME)``; ``--print-config`` shows its
recipe).

arm-st: per-joint (k1, k2, surface slope) of the arm's super-twisting controller on the random-phase disturbance family
at the actuator limit, inside the Seeber-Horn region of the family's per-joint worst-case L; arm-cst: the conditioned
super-twisting law at a tighter limit, with the plain law tuned beside it; arm-ist / arm-cist: the same for the proper
implicit super-twisting law and its conditioned form (Seeber & Andritsch 2025); exo-istsmc: the exoskeleton's ISTSMC
(surface poles, k1, k2, lam) on the paper's case 4 with its case-2 fault randomised; exo-ist: the same for its STSMC
(lam = -1/2) in the proper implicit form (poles, k1, k2). Writes DIR/tuned.json and figures; a checkpoint after every
iteration lets a rerun with the same DIR resume (``--no-resume`` starts over); arm-pdplus: the arm paper's PD+ per-joint
(wn, zeta), kp = wn^2, kv = 2 zeta wn, on the random-phase family at the actuator limit, simulated in continuous time
(DIR/tuned.json only). See docs/tuning.md.
"""

from __future__ import annotations

from ._common import CliError, check_output_folder

HELP = ("tune gains: DIR/tuned.json (arm-st, arm-cst, arm-ist, arm-cist: random-phase family; exo-istsmc, exo-ist: "
        "case 4 + fault; arm-pdplus: PD+ (wn, zeta))")


def add_arguments(p):
    from ..tune.cli import add_arguments as _add

    _add(p)


def check_arguments(args):
    from ..tune.cli import load_config

    if getattr(args, "print_config", False):
        return
    if args.out is None:
        raise CliError("--out: required (the output folder), unless --print-config")
    check_output_folder(args.out)
    try:
        load_config(args.target, args.config)
    except ValueError as e:
        raise CliError(str(e)) from None


def cli_main(args) -> int:
    from ..tune.cli import cli_main as _main

    return _main(args)

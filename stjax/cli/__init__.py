"""The ``stjax`` command line.

Each subcommand is one module of this package with ``HELP`` (one line), ``add_arguments(parser)`` and
``cli_main(args) -> int``; ``COMMANDS`` below is the registry (adding a subcommand = one module + one line).
Entry points enable float64 (the library itself never does).

Exit codes (also in ``stjax --help``): 0 success; 1 a check ran and failed (``stjax stability``: not certified / not stable); 2 bad input
(one line on stderr naming the option or key, the value and what is allowed; with ``--json`` also a JSON object on
stdout); 130 interrupted (Ctrl-C: the previous complete output is kept, the partial one is named).
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from . import _common
from ._common import EXIT_INTERRUPTED, EXIT_USAGE, CliError, Parser, report_error

# The registry: subcommand name -> module (relative to this package). Each module defines HELP, add_arguments,
# cli_main. `tune` and `export-mjcf` plug in here as one line each.
COMMANDS = {
    "demo": ".demo",
    "reproduce": ".reproduce",
    "stability": ".stability",
    "stability-map": ".stability_map",
    "export-mjcf": ".export_mjcf",
    "tune": ".tune",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stjax")
    except PackageNotFoundError:  # running from a source tree that is not installed
        from .. import __version__

        return __version__


def build_parser() -> Parser:
    parser = Parser(prog="stjax", description=__doc__.splitlines()[0],
                    epilog="exit codes: 0 ok; 1 a check failed (stability: not certified); 2 bad input; "
                           "130 interrupted")
    parser.add_argument("--version", action="version", version=f"stjax {_version()}")
    parser.add_argument("--float32", action="store_true", help="compute in float32 (default: float64)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for name, module in COMMANDS.items():
        mod = importlib.import_module(module, __name__)
        p = sub.add_parser(name, help=mod.HELP, description=(mod.__doc__ or mod.HELP).strip(),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(_module=mod)
        mod.add_arguments(p)
    return parser


def main(argv=None) -> int:
    as_program = argv is None  # the `stjax` script and `python -m stjax.cli`; in-process callers pass argv
    argv = sys.argv[1:] if argv is None else list(argv)
    _common.ARGV[:] = argv
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"stjax {args.command}"
    as_json = bool(getattr(args, "json", False))
    try:
        check = getattr(args._module, "check_arguments", None)
        if check is not None:  # everything the command can check before importing JAX; an int: exit with it
            rc = check(args)
            if rc is not None:
                return int(rc)
        import jax

        if not args.float32:
            jax.config.update("jax_enable_x64", True)
        return int(args._module.cli_main(args) or 0)
    except CliError as e:
        return report_error(str(e), prog=prog, as_json=as_json, code=EXIT_USAGE)
    except (ValueError, OSError) as e:  # the library's refusals and the file system's, as one line
        if os.environ.get("STJAX_TRACEBACK"):
            raise
        return report_error(f"{type(e).__name__}: {e} (STJAX_TRACEBACK=1 shows where)", prog=prog, as_json=as_json,
                            code=EXIT_USAGE)
    except KeyboardInterrupt:
        if as_program:  # a second Ctrl-C must not interrupt the way out (in-process callers keep their handler)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(f"{prog}: interrupted", file=sys.stderr)
        if as_program:  # leave now: an interpreter teardown racing XLA's threads mid-compile can segfault (-11)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(EXIT_INTERRUPTED)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())

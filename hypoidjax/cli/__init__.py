"""``hypoidjax`` command line: a thin layer over the public API.

Each command is one module of this package exposing ``add_parser(subparsers)``, which registers
its parser with ``func=`` set to the handler ``(args) -> int``; `COMMANDS` lists them in the
order ``hypoidjax --help`` shows them.

Exit codes: 0 success, 1 the computation finished but did not succeed everywhere (the files
are written and say where), 2 bad input or an output path that cannot be written (one line on
stderr naming the option, config key or path), 130 interrupted, 141 standard output closed by its
reader (quietly).
"""

import argparse
import os
import sys

from ..io import check_output_dir
from . import frf, optimize, presets, sensitivity, simulate, studies, study, sweep
from ._common import compilation_cache


COMMANDS = (frf, sweep, simulate, sensitivity, optimize, study, presets, studies)


def build_parser() -> argparse.ArgumentParser:
    """The ``hypoidjax`` argument parser with every command of `COMMANDS`."""
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="hypoidjax",
        description="Nonlinear dynamics of hypoid gear drivelines (JAX). "
        "Start with `hypoidjax presets` and `hypoidjax frf ch3-baseline --out out/`.",
    )
    parser.add_argument("--version", action="version", version=f"hypoidjax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Run the command line `argv` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "out", None) is not None:  # a bad --out fails before the inputs are loaded
            check_output_dir(args.out)
        compiles = hasattr(args, "no_cache") and not getattr(args, "dump_config", False)
        args.cache = compilation_cache(args) if compiles else None
        return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader went away (`hypoidjax presets | head`): stop quietly
        _silence_stdout()
        return 141  # 128 + SIGPIPE, as a shell reports a command stopped by a closed pipe
    except (ValueError, OSError) as e:  # bad input or an unwritable path: one clear line
        print(f"hypoidjax {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = getattr(args, "interrupt_hint", "")
        print(f"hypoidjax {args.command}: interrupted" + (f"; {hint}" if hint else ""), file=sys.stderr)
        return 130


def _silence_stdout() -> None:
    """Point stdout at the null device, so that the exit's flush does not fail on the closed
    pipe again (Python's advice for `BrokenPipeError`)."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # not a file descriptor (an in-process caller)
        pass


def _one_line(e: Exception) -> str:
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        return f"{e.strerror}: '{e.filename}'"
    return " ".join(str(e).split())


def entry() -> None:
    """The ``hypoidjax`` console script: `main`, then a prompt exit.

    After a JAX run the interpreter's teardown (clearing the modules, destroying the XLA
    client and its executables) takes 0.4-0.7 s on a 2-core CPU, a sixth of a repeated
    ``hypoidjax frf ch3-baseline``. Once the command has returned, every file is written and
    closed, so the exit handlers are run, the streams flushed, and the process ends without
    the teardown. ``HYPOIDJAX_FULL_EXIT=1`` keeps the ordinary exit (e.g. for tools that
    inspect the interpreter at shutdown). `main` itself, called from Python, exits nothing.
    """
    code = main()
    if os.environ.get("HYPOIDJAX_FULL_EXIT"):
        sys.exit(code)
    import atexit

    atexit._run_exitfuncs()  # logging, coverage, thread pools: what an ordinary exit would run
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    entry()

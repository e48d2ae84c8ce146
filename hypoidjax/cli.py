"""``hypoidjax`` command line: a thin layer over the public API.

Sub-commands live in small modules (``_cli_*.py``), each exposing ``add_parser(subparsers)``
that registers its parser with ``func=`` set to the handler ``(args) -> int``.
"""

import argparse
import sys


def _build_parser() -> argparse.ArgumentParser:
    from . import __version__, _cli_study

    parser = argparse.ArgumentParser(
        prog="hypoidjax", description="Nonlinear dynamics of hypoid gear drivelines (JAX)."
    )
    parser.add_argument("--version", action="version", version=f"hypoidjax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    modules = [_cli_study]
    for name in ("_cli_frf", "_cli_analysis"):
        try:
            modules.append(__import__(f"hypoidjax.{name}", fromlist=["add_parser"]))
        except ModuleNotFoundError as e:  # a command module not present in this build
            if e.name != f"hypoidjax.{name}":
                raise
    for m in modules:
        m.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as e:  # bad input: one clear line, no traceback
        print(f"hypoidjax {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""``hypoidjax study NAME --out DIR [--quick]``: run one dissertation study of [`hypoidjax.studies`][]."""

from ..io import prepare_output_dir, write_json
from ._common import add_cache_argument, add_out_argument


def _cmd(args) -> int:
    from ..studies import get_study

    study = get_study(args.name)
    out = prepare_output_dir(args.out)
    summary = study.run(out, quick=args.quick)
    if not (out / "summary.json").exists():
        write_json(out / "summary.json", summary)
    print(f"study {args.name}: wrote {out}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "study",
        help="run one dissertation study (a figure or figure group)",
        description="Run one dissertation study; it writes its figures, CSV data and summary.json "
        "under --out. List the studies with `hypoidjax studies`.",
    )
    p.add_argument("name", metavar="NAME", help="study name, e.g. ch3-validation (see `hypoidjax studies`)")
    add_out_argument(p)
    p.add_argument("--quick", action="store_true", help="coarse, fast version (seconds to minutes; default: full run)")
    add_cache_argument(p)
    p.set_defaults(func=_cmd)

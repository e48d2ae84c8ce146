"""``hypoidjax studies``: the dissertation studies with one-line descriptions."""


def _cmd(args) -> int:
    from ..studies import STUDIES

    width = max((len(s.NAME) for s in STUDIES), default=0)
    for s in STUDIES:
        print(f"{s.NAME:<{width}}  {s.DESCRIPTION}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "studies",
        help="list the dissertation studies (names for `hypoidjax study`)",
        description="List the dissertation studies with one-line descriptions; run one with "
        "`hypoidjax study NAME --out DIR [--quick]`.",
    )
    p.set_defaults(func=_cmd)

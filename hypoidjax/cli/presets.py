"""``hypoidjax presets``: the named cases with one-line descriptions."""


def _cmd(args) -> int:
    from ..presets import PRESETS

    width = max(map(len, PRESETS), default=0)
    for name, (description, _) in PRESETS.items():
        print(f"{name:<{width}}  {description}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "presets",
        help="list the preset models (names for PRESET_OR_CONFIG)",
        description="List the preset models with one-line descriptions. Use a name wherever a "
        "command takes PRESET_OR_CONFIG, or as `preset = NAME` in a TOML config.",
    )
    p.set_defaults(func=_cmd)

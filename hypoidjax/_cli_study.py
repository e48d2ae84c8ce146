"""``hypoidjax study NAME --out DIR [--quick]``: run one dissertation study.

A study is a script ``studies/<name with '-' as '_'>.py`` defining
``run(out: pathlib.Path, quick: bool = False) -> dict`` that writes its figures, CSV data and
``summary.json`` under `out` and returns the summary. In an installed wheel the scripts are
shipped as ``hypoidjax/_studies``; in a source checkout they are read from ``studies/``.
"""

import importlib.util
import json
import pathlib
import sys


def _study_dirs() -> list[pathlib.Path]:
    here = pathlib.Path(__file__).resolve().parent
    return [here / "_studies", here.parent / "studies"]


def study_names() -> list[str]:
    names = set()
    for d in _study_dirs():
        if d.is_dir():
            names |= {p.stem.replace("_", "-") for p in d.glob("*.py") if not p.stem.startswith("_")}
    return sorted(names)


def load_study(name: str):
    """Import the study module called `name` (e.g. ``"ch3-validation"``)."""
    fname = name.replace("-", "_") + ".py"
    for d in _study_dirs():
        path = d / fname
        if path.is_file():
            if str(d) not in sys.path:  # studies may share private helpers (studies/_*.py)
                sys.path.insert(0, str(d))
            spec = importlib.util.spec_from_file_location(f"hypoidjax_study_{path.stem}", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            return module
    raise ValueError(f"unknown study {name!r}; expected one of: {', '.join(study_names())}")


def run_study(name: str, out, quick: bool = False) -> dict:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = load_study(name).run(out, quick=quick)
    if not (out / "summary.json").exists():
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    return summary


def script_main(run, description: str | None = None) -> None:
    """``python studies/NAME.py --out DIR [--quick]``: the same study without the CLI."""
    import argparse

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--quick", action="store_true", help="coarse, fast version")
    a = ap.parse_args()
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    print(json.dumps(run(out, quick=a.quick), indent=2, default=float))


def _cmd(args) -> int:
    run_study(args.name, args.out, quick=args.quick)
    print(f"study {args.name}: wrote {args.out}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("study", help="run a dissertation study (figure or figure group)")
    p.add_argument("name", help="study name, e.g. ch3-validation")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="coarse, fast version (seconds)")
    p.set_defaults(func=_cmd)

"""MkDocs hook: fill the API reference pages with every public name of `hypoidjax`.

The public API is what ``hypoidjax/__init__.py`` re-exports (``from .mod import Name as Name``,
at the top level or, for the names imported on first use, under ``if TYPE_CHECKING:``).
Each page of `GROUPS` lists the names imported from the modules under its prefixes; the page
``api/other.md`` gets the rest, so a new export always appears somewhere. A page asks for its
names with the marker ``<!-- api-members -->``; ``<!-- api-members hypoidjax.io -->`` lists
the re-exports of a subpackage instead.
"""

import ast
import pathlib
import re


ROOT = pathlib.Path(__file__).resolve().parents[2]
MARKER = re.compile(r"<!-- api-members( [\w.]+)? -->")
#: API page -> module prefixes (relative to the package) whose exports it documents.
GROUPS = {
    "api/systems.md": ("_system", "_systems", "_fourier", "presets", "_physics"),
    "api/harmonic-balance.md": ("_solvers.hbm", "_solvers.condensed", "_solvers.continuation", "_solvers.floquet"),
    "api/bifurcations.md": ("_solvers.bifurcation", "_workflows.subharmonics", "_workflows.existence"),
    "api/integration.md": ("_solvers.integrate", "_solvers.analysis", "_workflows.sweeps"),
    "api/sensitivity.md": ("_workflows.sensitivity", "_workflows.design", "_workflows.batch", "_cache"),
    "api/components.md": ("_components",),
}
OTHER = "api/other.md"


def public_names(package: str = "hypoidjax") -> dict[str, str]:
    """Re-exported name of `package` -> the module (relative, dotted) it comes from, in file order."""
    init = ROOT.joinpath(*package.split("."), "__init__.py")
    out = {}
    body = ast.parse(init.read_text()).body
    # names imported on first use are declared under ``if TYPE_CHECKING:`` (same form)
    guarded = [n for n in body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING"]
    for node in body + [m for g in guarded for m in g.body]:
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            for a in node.names:
                if a.asname == a.name and not a.name.startswith("_"):
                    out[a.name] = node.module
    return out


def _page_of(module: str) -> str:
    for page, prefixes in GROUPS.items():
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return page
    return OTHER


def members(page: str) -> list[str]:
    return [n for n, m in public_names().items() if _page_of(m) == page]


def _expand(match, page) -> str:
    package = (match.group(1) or "").strip()
    if package:
        names = [f"{package}.{n}" for n in public_names(package)]
    else:
        names = [f"hypoidjax.{n}" for n in members(page)]
    return "\n\n".join(f"::: {n}" for n in names) or "*(nothing exported here yet)*"


def on_page_markdown(markdown, page, **kwargs):
    return MARKER.sub(lambda m: _expand(m, page.file.src_uri), markdown)

"""MkDocs hook: the *Tutorials* section of the navigation lists every notebook in notebooks/.

Titles come from each notebook's first Markdown heading, so a new notebook needs no edit of
mkdocs.yml.
"""

import json
import pathlib


NOTEBOOKS = pathlib.Path(__file__).resolve().parents[2] / "notebooks"


def _title(path: pathlib.Path) -> str:
    for cell in json.loads(path.read_text()).get("cells", []):
        if cell.get("cell_type") == "markdown":
            for line in "".join(cell.get("source", [])).splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return path.stem


def on_config(config, **kwargs):
    pages = [{_title(p): f"notebooks/{p.name}"} for p in sorted(NOTEBOOKS.glob("*.ipynb"))]
    for item in config["nav"] or []:
        if isinstance(item, dict) and "Tutorials" in item:
            item["Tutorials"] = pages
    return config

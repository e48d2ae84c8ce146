"""Execute every notebook in notebooks/ (their quick forms) with nbclient, so the tutorials stay true.

Slow (the four take 0.5-4 minutes each): ``python -m pytest -m slow tests/test_notebooks.py``.
A notebook fails the test when any cell raises.
"""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient


pytestmark = pytest.mark.slow

NOTEBOOKS = sorted((pathlib.Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_every_notebook_is_collected():
    assert len(NOTEBOOKS) >= 4
    assert [p.stem[:2] for p in NOTEBOOKS] == [f"{i:02d}" for i in range(1, len(NOTEBOOKS) + 1)]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # the kernel inherits the environment (Agg backend)

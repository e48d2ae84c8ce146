"""``python -m hypoidjax``: the same as the ``hypoidjax`` command."""

from .cli import entry


entry()

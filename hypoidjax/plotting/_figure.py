"""Figures drawn on an explicit Agg canvas: no pyplot state, the global backend untouched."""

import pathlib

from ..io import atomic_write


def new_figure(nrows: int = 1, ncols: int = 1, size=(7, 4.5), **subplot_kw):
    """A `matplotlib.figure.Figure` on its own Agg canvas and its axes array ``(nrows, ncols)``.

    `size` is the size of one panel in inches.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **subplot_kw)
    return fig, axes


def new_axes(size=(5, 4)):
    """One axes on a new Agg figure."""
    return new_figure(1, 1, size)[1][0, 0]


def save_figure(fig, path, dpi: int = 110) -> pathlib.Path:
    """Write `fig` to `path` atomically (temporary file, then rename); the format follows the suffix (default PNG)."""
    p = pathlib.Path(path)
    fig.tight_layout()
    fmt = p.suffix.lstrip(".") or "png"
    return atomic_write(p, lambda f: fig.savefig(f, dpi=dpi, format=fmt), binary=True)

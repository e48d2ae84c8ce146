"""Figures (matplotlib, imported only by the CLI, the studies and users).

Every plotting function draws on a given `Axes` or on a `matplotlib.figure.Figure` with its own Agg
canvas, labels every series and axis with its unit, and leaves pyplot and the global backend
alone.
"""

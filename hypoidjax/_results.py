"""Result codes of hypoidjax solvers and their readable messages."""

import equinox as eqx
import numpy as np


class RESULTS(eqx.Enumeration):  # pyright: ignore[reportGeneralTypeIssues]
    """Result codes. Items are messages; compare with ``sol.result == RESULTS.successful``.

    The first four have the names (not the integer values) of optimistix's codes for the same
    outcomes; this enumeration does not extend optimistix's, whose import (with lineax's, 0.2 s)
    every process would otherwise pay: the solvers that call optimistix import it when they run.
    [`hypoidjax.result_message`][] turns a code (of this or any other `equinox.Enumeration`,
    e.g. `diffrax.RESULTS` or `optimistix.RESULTS`) into its message.
    """

    successful = ""
    max_steps_reached = "The maximum number of solver steps was reached. Try increasing `max_steps`."
    nonlinear_divergence = "Nonlinear solve diverged."
    nonfinite = "Nonfinite (inf or nan) values detected during solve."
    continuation_step_too_small = (
        "The continuation corrector failed even at the minimum step size; the branch ends at the last converged point."
    )
    max_branch_points = "The branch buffer is full before the end of the frequency range."
    left_range = "The branch left the frequency range."
    start_failed = "Newton did not converge at the starting frequency."


def _first_line(text: str) -> str:
    return text.strip().split("\n\n", 1)[0].replace("\n", " ")


def result_message(result):
    """The readable message of a result code: ``"successful"`` for success, otherwise the first
    paragraph of the code's message (e.g. ``"The branch buffer is full before the end of the
    frequency range."``).

    `result` is a concrete item of `RESULTS`, `optimistix.RESULTS`, `diffrax.RESULTS` or any
    `equinox.Enumeration`; a batch of codes (from `vmap`) gives a nested list of messages of
    the batch's shape.
    """
    enum = getattr(result, "_enumeration", None)
    if enum is None:
        raise ValueError(f"`result_message(result=...)` got {type(result).__name__}; expected a result code.")
    messages = enum._index_to_message
    values = np.asarray(result._value)
    text = np.vectorize(lambda v: "successful" if v == 0 else _first_line(messages[v]), otypes=[object])(values)
    return text.item() if values.ndim == 0 else text.tolist()

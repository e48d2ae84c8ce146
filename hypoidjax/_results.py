"""Result codes of hypoidjax solvers (extend optimistix's), and their readable messages."""

import numpy as np
import optimistix as optx


class RESULTS(optx.RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """Result codes. Items are messages; compare with ``sol.result == RESULTS.successful``.

    [`hypoidjax.result_message`][] turns a code (of this or any other `equinox.Enumeration`,
    e.g. `diffrax.RESULTS`) into its message.
    """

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

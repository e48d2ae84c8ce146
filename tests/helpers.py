"""Reference systems and finite-difference checks shared by the tests."""

import re

import jax.numpy as jnp
import numpy as np


def finite_difference_jacobian(fn, x, eps=None):
    """Central-difference Jacobian of `fn` (flattened) at `x` (x64)."""
    x = np.asarray(x, float)
    eps = eps or np.sqrt(np.finfo(float).eps) * max(1.0, np.max(np.abs(x)))
    f0 = np.asarray(fn(jnp.asarray(x))).ravel()
    jac = np.zeros((f0.size, x.size))
    for k in range(x.size):
        dx = np.zeros(x.size)
        dx[k] = eps
        fp = np.asarray(fn(jnp.asarray(x + dx.reshape(x.shape)))).ravel()
        fm = np.asarray(fn(jnp.asarray(x - dx.reshape(x.shape)))).ravel()
        jac[:, k] = (fp - fm) / (2 * eps)
    return jac


def two_dof_linear():
    import hypoidjax as hj

    m = np.diag([1.0, 2.0])
    k = np.array([[3.0, -1.0], [-1.0, 1.5]])
    c = 0.02 * m + 0.01 * k
    return hj.LinearSystem(m, c, k, [1.0, 0.0], [0.0, 0.5], [0.2, 0.0])


def matched_distance(a, b) -> float:
    """Largest distance between the eigenvalues `a` and `b` paired one to one (greedy, nearest first)."""
    a, b = list(np.asarray(a)), list(np.asarray(b))
    worst = 0.0
    while a:
        d = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
        i, j = np.unravel_index(np.argmin(d), d.shape)
        worst = max(worst, float(d[i, j]))
        a.pop(i), b.pop(j)
    return worst


#: Elementwise operations that cost far more than an add or a multiply.
_EXPENSIVE = {"exponential", "sine", "cosine", "divide", "log", "power", "sqrt", "rsqrt", "tanh", "atan2", "tan"}
_HLO_LINE = re.compile(r"^\s*(?:ROOT )?%([\w.\-]+) = \w+\[([0-9,]*)\]\S* ([\w\-]+)\((.*?)\)(.*)$")


def recomputed_broadcasts(hlo: str, min_elements: int = 256) -> list[str]:
    """Broadcasts inside the fusions of an optimised HLO module (`compiled.as_text()`) that
    repeat a computed operand along an outer dimension, with an expensive operation in it.

    XLA's CPU loop emitter evaluates a fused producer once per output element, and only
    values that vary with the inner loop indices alone are hoisted out of the outer loops: a
    complex ``exp`` of 72 eigenvalues broadcast over 128 rows is evaluated 128 times. Returns
    one line per such broadcast (its output shape and the source's operation).
    """
    found = []
    for comp in hlo.split("\n\n"):
        lines = comp.strip().split("\n")
        if not lines or not lines[0].startswith("%fused"):
            continue
        ops = {}
        for line in lines[1:]:
            if m := _HLO_LINE.match(line):
                name, shape, opcode, args, rest = m.groups()
                ops[name] = ([int(d) for d in shape.split(",") if d], opcode, re.findall(r"%([\w.\-]+)", args), rest)

        def expensive(name, seen):
            if name in seen or name not in ops:
                return False
            seen.add(name)
            _, opcode, operands, _ = ops[name]
            return opcode in _EXPENSIVE or any(expensive(o, seen) for o in operands)

        for name, (shape, opcode, operands, rest) in ops.items():
            if opcode != "broadcast" or not operands or operands[0] not in ops:
                continue
            dims = re.search(r"dimensions=\{([0-9,]*)\}", rest)
            mapped = [int(d) for d in dims.group(1).split(",") if d] if dims else []
            outer = [d for d in range(len(shape)) if d not in mapped and shape[d] > 1 and mapped and d < max(mapped)]
            if outer and int(np.prod(shape)) >= min_elements and expensive(operands[0], set()):
                found.append(f"{name}: {shape} <- {ops[operands[0]][1]}")
    return found

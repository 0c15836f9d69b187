"""Trace-time shape checks for the public array functions (env, MPC).

Shapes are static under ``jit`` and ``vmap`` (per example), so a wrong shape is
refused while tracing, before any compile, with one line naming the function,
the argument, the expected and the received shape. Values are known only outside a
trace: :func:`check_finite` refuses NaN or infinite values of a concrete array and
leaves traced ones to the function's documented rule.
"""

from __future__ import annotations

import numpy as np

from common.errors import UserError


def shape_of(x) -> tuple:
    return tuple(np.shape(x))


def check_shape(where: str, name: str, x, *expected: tuple) -> None:
    """``x`` has one of the ``expected`` shapes (``None`` in a shape: any size there)."""
    got = shape_of(x)
    for want in expected:
        if len(want) == len(got) and all(w is None or w == g for w, g in zip(want, got)):
            return
    want = " or ".join(
        str(tuple("n" if w is None else w for w in e)).replace("'", "") for e in expected
    )
    raise UserError(f"{where}: argument '{name}' must have shape {want}, got {got}")


def check_finite(where: str, name: str, x) -> None:
    """A concrete ``x`` holds only finite values (traced values are not checked)."""
    import jax  # heavy: jax; the argument checks themselves need only numpy

    if isinstance(x, jax.core.Tracer):
        return
    if not np.all(np.isfinite(np.asarray(x))):
        raise UserError(f"{where}: argument '{name}' holds NaN or infinite values")

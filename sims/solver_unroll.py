"""Opt-in: MJX's constraint-solver loops traced as fixed-length masked loops.

MJX 3.17's Newton solver is a ``lax.while_loop`` (at most ``opt.iterations`` steps) with a
line search in a ``lax.scan`` of ``lax.cond`` (``opt.ls_iterations`` steps). On a GPU every
while-loop step hands its predicate to the host and each loop boundary cuts XLA's command
buffers (CUDA graphs) short; at the dataset's 46 scenes a physics step is launch- and
sync-bound (docs/bench/sim.md, "The solver"). Inside
:func:`masked_solver` both loops become their fixed maximum of masked steps: a step runs
only where the loop would still be running, so per scene the result is the loop's (under
``vmap`` the loops already run every scene's body and select). The price is a larger
program (compile time). ``PegRingEnv(solver="unrolled")``; config ``sim.solver``,
``jspartan bench sim --solver``. On an H200 it gave 1.33x physics at 46 scenes and 1.28x
at 4096 envs over the loops; on CPU it is 1.7x slower, so ``auto`` keeps the loops there.

``scanned`` (:func:`masked_solver` with ``mode="scanned"``) runs the same masked steps as
``lax.scan`` loops of fixed length instead of unrolling them: no predicate goes to the host
(a scan's trip count is static) and no ``lax.cond`` is left, while the program holds one
Newton step and one line-search step (unrolled: ``iterations x (1 + ls_iterations)``
copies), so it compiles about as fast as the loops. The results equal the unrolled ones
(test: ``test_masked_solver_loops_match_the_loops``). On one H100 its step is
slower, 0.89 ms against unrolled's 0.69 ms at 46 scenes (each of the 4 + 16 loop trips per
step is a separate launch sequence) and 0.90M against 1.02M env-steps/s at 4096, so ``auto``
picks ``unrolled`` on an accelerator; ``scanned`` stays for short runs, where compile time
dominates.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
from mujoco.mjx._src import solver as _solver

__all__ = ["masked_solver", "patched_loops"]

MODES = ("unrolled", "scanned")


def _masked_step(cond_fun, body_fun, val):
    go = cond_fun(val)
    new = body_fun(val)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(go, a, b), new, val)


def _unrolled(cond_fun, body_fun, init_val, n: int):
    val = init_val
    for _ in range(n):
        val = _masked_step(cond_fun, body_fun, val)
    return val


def _scanned(cond_fun, body_fun, init_val, n: int):
    def step(val, _):
        return _masked_step(cond_fun, body_fun, val), None

    return jax.lax.scan(step, init_val, None, length=n)[0]


class _Forward:
    """A module stand-in: ``overrides`` first, every other attribute from ``module``."""

    def __init__(self, module, **overrides):
        self._module, self._overrides = module, overrides

    def __getattr__(self, name):
        if name in self._overrides:
            return self._overrides[name]
        return getattr(self._module, name)


@contextlib.contextmanager
def patched_loops(newton_loop, line_search_loop):
    """While tracing inside, MJX's solver runs its Newton loop as ``newton_loop(cond, body,
    init)`` (for ``lax.while_loop``) and its line search as ``line_search_loop(cond, body,
    init, max_iter)`` (for ``_while_loop_scan``); MJX's module is restored on exit."""
    saved = (_solver.jax, _solver._while_loop_scan)
    _solver.jax = _Forward(jax, lax=_Forward(jax.lax, while_loop=newton_loop))
    _solver._while_loop_scan = line_search_loop
    try:
        yield
    finally:
        _solver.jax, _solver._while_loop_scan = saved


def masked_solver(iterations: int, mode: str = "unrolled"):
    """While tracing inside, MJX's solver loop runs ``iterations`` masked steps (the cap its
    own condition applies) and the line search ``ls_iterations`` masked steps, unrolled or
    as fixed-length scans (``mode``: one of ``MODES``)."""
    if mode not in MODES:
        raise ValueError(f"masked solver mode {mode!r}: use one of {MODES}")
    fixed = _unrolled if mode == "unrolled" else _scanned
    return patched_loops(lambda c, b, v: fixed(c, b, v, int(iterations)), fixed)

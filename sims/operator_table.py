"""Arm state machines as tables of named transitions (both tasks' scripted operators).

A :class:`Transition` holds together what one edge of a state machine is: its name, the
modes it leaves, its condition, the mode it enters and its effect on the arm's record.
:func:`step` evaluates a table for one tick: the first transition in table order whose
source matches the current mode and whose condition holds fires (earlier rows have
priority), and the fields its effect names take the effect's values. Pure and jittable; the
condition and effect functions read one tick's context, an object of the caller's choosing.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

Context = Any  # the caller's per-tick context, read by conditions, targets and effects


class Transition(NamedTuple):
    """One edge of an arm's state machine.

    name: what happens (for readers and error messages).
    source: the modes it leaves.
    when: ``ctx -> bool ()``, its condition.
    target: the mode it enters (an int, or ``ctx -> int32 ()``).
    effect: ``ctx -> {field: value}``, the fields of the arm's record it sets (or None).
    """

    name: str
    source: tuple[int, ...]
    when: Callable[[Context], jax.Array]
    target: int | Callable[[Context], jax.Array]
    effect: Callable[[Context], dict] | None = None


def conditions(table: tuple[Transition, ...], mode, ctx) -> list[jax.Array]:
    """Per transition: leaves ``mode`` and its condition holds (bool ())."""
    out = []
    for t in table:
        here = mode == t.source[0] if len(t.source) == 1 else jnp.isin(mode, jnp.array(t.source))
        out.append(here & t.when(ctx))
    return out


def first_true(conds: list[jax.Array]) -> list[jax.Array]:
    """The transition that fires: the first in table order whose condition holds."""
    out, earlier = [], jnp.zeros((), bool)
    for c in conds:
        out.append(c & ~earlier)
        earlier = earlier | c
    return out


def step(table: tuple[Transition, ...], mode, ctx, record: dict):
    """One tick of a state machine.

    Args:
      table: its transitions, highest priority first.
      mode: int32 () the current mode.
      ctx: the tick's context (read by each transition's functions).
      record: {field: value} the values of the fields that effects may set, as they are
        when no transition fires.

    Returns:
      (next mode int32 (), fired: bool () per transition, record with the effects of the
      transition that fired).
    """
    conds = conditions(table, mode, ctx)
    targets = [t.target(ctx) if callable(t.target) else t.target for t in table]
    nxt = jnp.select(conds, targets, mode)
    fired = first_true(conds)
    out = dict(record)
    for t, f in zip(table, fired):
        if t.effect is not None:
            for k, v in t.effect(ctx).items():
                if k not in out:
                    raise KeyError(f"transition {t.name!r} sets {k!r}, not a field of the record")
                out[k] = jnp.where(f, v, out[k])
    return nxt, fired, out

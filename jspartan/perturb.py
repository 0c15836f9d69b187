"""Bounded perturbations of one closed-loop episode: the search space of ``jspartan falsify``.

A :class:`Perturbation` holds the control points of two clamped cubic B-splines
over the episode (``N_KNOTS`` each, uniform in time):

* ``ms_knots`` (N_KNOTS, 3) [m]: an offset added to the scripted surgeon's tip
  path. Each knot lies in the ball ``|k| <= MS_OFFSET_MAX`` (2 cm); a B-spline
  stays in the convex hull of its knots, so the offset does too. The offset is
  switched on (over ``GATE_S``) once the surgeon has lifted the ring, so that it
  never spoils the surgeon's own grasp, and it moves no faster than the
  surgeon's free-space speed (``UserParams.speed``).
* ``conf_knots`` (N_KNOTS,): an offset added to the perceived confidence
  (clipped to [0, 1] afterwards), each knot in ``[-CONF_OFFSET_MAX,
  CONF_OFFSET_MAX]``; the perceived label is unchanged.

Search is done in the normalised coordinates ``z`` (every entry in [-1, 1], the
ms knots in the unit ball): :func:`from_unit` maps them to a Perturbation,
:func:`project_unit` is the projection of projected gradient steps.
:func:`basis` is the (n_ticks, N_KNOTS) spline basis, a numpy constant.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = [
    "N_KNOTS",
    "MS_OFFSET_MAX",
    "CONF_OFFSET_MAX",
    "GATE_S",
    "Perturbation",
    "basis",
    "zeros",
    "from_unit",
    "project_unit",
    "sample_unit",
    "to_dict",
    "from_dict",
]

N_KNOTS = 8
MS_OFFSET_MAX = 0.02  # [m]
CONF_OFFSET_MAX = 0.3
GATE_S = 1.0  # [s] ramp of the surgeon's offset once they have lifted the ring


@struct.dataclass
class Perturbation:
    """One episode's perturbation (see the module docstring).

    Attributes:
      ms_knots: (N_KNOTS, 3) surgeon tip offset control points [m].
      conf_knots: (N_KNOTS,) confidence offset control points.
    """

    ms_knots: jax.Array
    conf_knots: jax.Array


def basis(n_ticks: int, n_knots: int = N_KNOTS) -> np.ndarray:
    """(n_ticks, n_knots) clamped uniform cubic B-spline basis at t = 0 .. n_ticks - 1.

    Rows are non-negative and sum to 1 (Cox-de Boor recursion).
    """
    deg = 3
    inner = np.linspace(0.0, 1.0, n_knots - deg + 1)
    u = np.concatenate([np.zeros(deg), inner, np.ones(deg)])
    t = np.arange(n_ticks) / max(n_ticks - 1, 1)
    t = np.minimum(t, 1.0 - 1e-12)  # the last span is half-open
    b = np.array([(u[i] <= t) & (t < u[i + 1]) for i in range(len(u) - 1)], np.float64).T
    for k in range(1, deg + 1):
        nb = np.zeros((n_ticks, len(u) - 1 - k))
        for i in range(len(u) - 1 - k):
            d1, d2 = u[i + k] - u[i], u[i + k + 1] - u[i + 1]
            if d1 > 0:
                nb[:, i] += (t - u[i]) / d1 * b[:, i]
            if d2 > 0:
                nb[:, i] += (u[i + k + 1] - t) / d2 * b[:, i + 1]
        b = nb
    return b.astype(np.float32)


def zeros() -> Perturbation:
    """The nominal episode (no perturbation)."""
    return Perturbation(ms_knots=jnp.zeros((N_KNOTS, 3)), conf_knots=jnp.zeros(N_KNOTS))


def from_unit(z: Perturbation) -> Perturbation:
    """Normalised coordinates (unit ball / unit box) -> physical units."""
    return Perturbation(
        ms_knots=z.ms_knots * MS_OFFSET_MAX, conf_knots=z.conf_knots * CONF_OFFSET_MAX
    )


def project_unit(z: Perturbation) -> Perturbation:
    """Euclidean projection onto the normalised search space."""
    n = jnp.linalg.norm(z.ms_knots, axis=-1, keepdims=True)
    ms = z.ms_knots / jnp.maximum(n, 1.0)
    return Perturbation(ms_knots=ms, conf_knots=jnp.clip(z.conf_knots, -1.0, 1.0))


def sample_unit(key: jax.Array) -> Perturbation:
    """Uniform in the normalised search space (ms knots uniform in the unit ball)."""
    k_dir, k_rad, k_conf = jax.random.split(key, 3)
    d = jax.random.normal(k_dir, (N_KNOTS, 3))
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    r = jax.random.uniform(k_rad, (N_KNOTS, 1)) ** (1.0 / 3.0)
    conf = jax.random.uniform(k_conf, (N_KNOTS,), minval=-1.0, maxval=1.0)
    return Perturbation(ms_knots=d * r, conf_knots=conf)


def to_dict(p: Perturbation) -> dict:
    """JSON-ready physical values; float32 -> Python float is exact, so is the way back."""
    return {
        "ms_knots_m": np.asarray(p.ms_knots, np.float32).tolist(),
        "conf_knots": np.asarray(p.conf_knots, np.float32).tolist(),
    }


def from_dict(d: dict) -> Perturbation:
    """Inverse of :func:`to_dict`; raises ValueError on a wrong shape or an out-of-bound value."""
    ms = np.asarray(d["ms_knots_m"], np.float32)
    conf = np.asarray(d["conf_knots"], np.float32)
    if ms.shape != (N_KNOTS, 3) or conf.shape != (N_KNOTS,):
        raise ValueError(f"expects ms_knots_m ({N_KNOTS}, 3) and conf_knots ({N_KNOTS},)")
    if not (np.all(np.isfinite(ms)) and np.all(np.isfinite(conf))):
        raise ValueError("perturbation values must be finite")
    if np.linalg.norm(ms, axis=-1).max() > MS_OFFSET_MAX * (1 + 1e-5):
        raise ValueError(f"an ms knot is longer than {MS_OFFSET_MAX} m")
    if np.abs(conf).max() > CONF_OFFSET_MAX * (1 + 1e-5):
        raise ValueError(f"a confidence knot is outside +-{CONF_OFFSET_MAX}")
    return Perturbation(ms_knots=jnp.asarray(ms), conf_knots=jnp.asarray(conf))

"""Analytic ray-primitive intersections (MuJoCo geom conventions), vectorised in JAX.

Vectors are tuples of three arrays (x, y, z) rather than arrays with a
trailing axis of 3: every dot product is then an elementwise expression that
XLA fuses into one loop, several times faster on CPU than reductions over a
minor axis of size 3.

A primitive is given by its centre ``pos`` (K, 3), rotation ``mat``
(K, 3, 3) (columns: local axes in the world) and MuJoCo ``size`` (K, 3):
plane (half x, half y; 0 = infinite), sphere (radius), capsule and cylinder
(radius, half length along local z), box (half sizes). Rays share one origin
``o`` (3 scalars) and have unit directions ``d`` (3 arrays of shape (N,)), so
``t`` is a distance.

``intersect`` returns (K, N) distances with ``inf`` where a ray misses;
``normal`` returns the unit outward normal (3 arrays (N,)) at hit points ``p``
of per-ray primitives (pos (N, 3), mat (N, 3, 3), size (N, 3)).

Quadratics are solved about the point of each ray closest to the
primitive's centre (``t0``), which keeps float32 accurate for millimetre
geoms seen from tens of centimetres.
"""

from __future__ import annotations

import jax.numpy as jnp

PLANE, SPHERE, CAPSULE, CYLINDER, BOX = 0, 2, 3, 5, 6  # mujoco.mjtGeom values
SUPPORTED = (PLANE, SPHERE, CAPSULE, CYLINDER, BOX)
_INF = jnp.inf
_TINY = 1e-20


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cols(x, j=None):
    """(K, 3) -> 3 arrays (K, 1); (K, 3, 3) with column j -> 3 arrays (K, 1)."""
    return tuple((x[:, i] if j is None else x[:, i, j])[:, None] for i in range(3))


def _near(o, d, c):
    """t0 of the ray point closest to each centre c, and that point minus c: (K, N)."""
    t0 = dot(tuple(ci - oi for ci, oi in zip(c, o)), d)
    rel = tuple(oi + t0 * di - ci for oi, di, ci in zip(o, d, c))
    return t0, rel


def _sphere(o, d, pos, mat, size):
    t0, rel = _near(o, d, _cols(pos))
    h = size[:, None, 0] ** 2 - dot(rel, rel)
    t = t0 - jnp.sqrt(jnp.maximum(h, 0.0))
    return jnp.where((h >= 0) & (t > 0), t, _INF)


def _capsule(o, d, pos, mat, size, caps: bool = True):
    """Capsule (caps=True: spherical ends) or cylinder (flat ends) along local z."""
    r, hl = size[:, None, 0], size[:, None, 1]
    ax = _cols(mat, 2)
    t0, rel = _near(o, d, _cols(pos))
    oa = tuple(x + hl * a for x, a in zip(rel, ax))  # ray point minus the end pos - hl * ax
    baba = (2 * hl) ** 2
    bard = 2 * hl * dot(ax, d)
    baoa = 2 * hl * dot(ax, oa)
    qa = baba - bard * bard
    qb = baba * dot(d, oa) - baoa * bard
    qc = baba * dot(oa, oa) - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    ok = (h >= 0) & (jnp.abs(qa) > _TINY)
    sh = jnp.sqrt(jnp.maximum(h, 0.0))
    tb = (-qb - sh) / jnp.where(ok, qa, 1.0)
    y = baoa + tb * bard
    body = ok & (y > 0) & (y < baba)
    if caps:
        # Sphere at the nearer end.
        far = y > 0
        oc = tuple(jnp.where(far, x - 2 * hl * a, x) for x, a in zip(oa, ax))
        b2 = dot(d, oc)
        h2 = b2 * b2 - (dot(oc, oc) - r * r)
        tc = -b2 - jnp.sqrt(jnp.maximum(h2, 0.0))
        end = (h2 >= 0) & (h >= 0)
    else:
        # Flat disc at the end the ray crosses first.
        tc = (jnp.where(y < 0, 0.0, baba) - baoa) / jnp.where(jnp.abs(bard) > _TINY, bard, _TINY)
        end = (jnp.abs(qb + qa * tc) < sh) & (h >= 0)
    tl = jnp.where(body, tb, jnp.where(end, tc, _INF))
    t = t0 + tl
    return jnp.where(jnp.isfinite(tl) & (t > 0), t, _INF)


def _box(o, d, pos, mat, size):
    oc = tuple(oi - c for oi, c in zip(o, _cols(pos)))
    tmin, tmax = -_INF, _INF
    for j in range(3):
        a = _cols(mat, j)
        ol, dl = dot(a, oc), dot(a, d)
        inv = 1.0 / jnp.where(jnp.abs(dl) > 1e-12, dl, 1e-12)
        s = size[:, None, j]
        t1, t2 = (-s - ol) * inv, (s - ol) * inv
        tmin = jnp.maximum(tmin, jnp.minimum(t1, t2))
        tmax = jnp.minimum(tmax, jnp.maximum(t1, t2))
    return jnp.where((tmax >= tmin) & (tmin > 0), tmin, _INF)


def _plane(o, d, pos, mat, size):
    n, c = _cols(mat, 2), _cols(pos)
    den = dot(n, d)
    ok = jnp.abs(den) > 1e-12
    t = dot(n, tuple(ci - oi for ci, oi in zip(c, o))) / jnp.where(ok, den, 1.0)
    p = tuple(oi + t * di - ci for oi, di, ci in zip(o, d, c))
    lx, ly = dot(p, _cols(mat, 0)), dot(p, _cols(mat, 1))
    hx, hy = size[:, None, 0], size[:, None, 1]
    inside = ((hx <= 0) | (jnp.abs(lx) <= hx)) & ((hy <= 0) | (jnp.abs(ly) <= hy))
    return jnp.where(ok & (t > 0) & inside, t, _INF)


def intersect(gtype: int, o, d, pos, mat, size):
    """Hit distances (K, N) of N rays with K primitives of one type (``inf``: miss)."""
    d = tuple(x[None, :] for x in d)
    fn = {SPHERE: _sphere, BOX: _box, PLANE: _plane}.get(gtype)
    if gtype == CAPSULE or gtype == CYLINDER:
        return _capsule(o, d, pos, mat, size, caps=gtype == CAPSULE)
    if fn is None:
        raise ValueError(f"geom type {gtype} is not supported by the ray caster")
    return fn(o, d, pos, mat, size)


def normal(gtype: int, p, pos, mat, size):
    """Unit outward normal (3 arrays (N,)) at points p on per-point primitives of one type."""
    rel = tuple(p[i] - pos[:, i] for i in range(3))
    col = lambda j: tuple(mat[:, i, j] for i in range(3))
    if gtype == SPHERE:
        n = rel
    elif gtype in (CAPSULE, CYLINDER):
        ax, hl = col(2), size[:, 1]
        h = dot(rel, ax)
        hc = jnp.clip(h, -hl, hl)
        n = tuple(r - hc * a for r, a in zip(rel, ax))
        if gtype == CYLINDER:
            cap = jnp.abs(h) >= hl * (1 - 1e-4)
            n = tuple(jnp.where(cap, jnp.sign(h) * a, x) for x, a in zip(n, ax))
    elif gtype == BOX:
        loc = [dot(rel, col(j)) / jnp.maximum(size[:, j], 1e-9) for j in range(3)]
        big = jnp.argmax(jnp.abs(jnp.stack(loc)), 0)
        w = [jnp.where(big == j, jnp.sign(loc[j]), 0.0) for j in range(3)]
        n = tuple(sum(w[j] * mat[:, i, j] for j in range(3)) for i in range(3))
    elif gtype == PLANE:
        n = col(2)
    else:
        raise ValueError(f"geom type {gtype} is not supported by the ray caster")
    inv = 1.0 / jnp.maximum(jnp.sqrt(dot(n, n)), 1e-12)
    return tuple(x * inv for x in n)

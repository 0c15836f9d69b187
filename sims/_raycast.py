"""Analytic ray-primitive intersections (MuJoCo geom conventions), vectorised in JAX.

Every primitive is given by its centre ``pos`` (K, 3), rotation ``mat``
(K, 3, 3) (columns: local axes in the world) and MuJoCo ``size`` (K, 3):
plane (half x, half y; 0 = infinite), sphere (radius), capsule and cylinder
(radius, half length along local z), box (half sizes). Rays share one origin
``o`` (3,) and have unit directions ``d`` (N, 3), so ``t`` is a distance.

``intersect`` returns (K, N) distances with ``inf`` where a ray misses;
``normal`` returns unit outward normals at hit points ``p`` (N, 3) of
per-ray primitives (pos (N, 3), mat (N, 3, 3), size (N, 3)).

Quadratics are solved about the point of the ray closest to the primitive's
centre (``t0``), which keeps float32 accurate for millimetre geoms seen from
tens of centimetres.
"""

from __future__ import annotations

import jax.numpy as jnp

PLANE, SPHERE, CAPSULE, CYLINDER, BOX = 0, 2, 3, 5, 6  # mujoco.mjtGeom values
SUPPORTED = (PLANE, SPHERE, CAPSULE, CYLINDER, BOX)
_INF = jnp.inf


def _dot(a, b):
    return jnp.sum(a * b, axis=-1)


def _near(o, d, pos):
    """Distance t0 along each ray to the point closest to each centre, and that point - centre."""
    t0 = _dot(pos[:, None, :] - o, d[None])  # (K, N)
    rel = o + t0[..., None] * d[None] - pos[:, None, :]  # (K, N, 3)
    return t0, rel


def _sphere(o, d, pos, mat, size):
    t0, rel = _near(o, d, pos)
    c = _dot(rel, rel) - size[:, None, 0] ** 2
    h = -c  # b = 0 at the closest point
    t = t0 - jnp.sqrt(jnp.maximum(h, 0.0))
    return jnp.where((h >= 0) & (t > 0), t, _INF)


def _capsule(o, d, pos, mat, size, caps: bool = True):
    """Capsule (caps=True: spherical ends) or cylinder (flat ends) along local z."""
    r, hl = size[:, None, 0], size[:, None, 1]
    ax = mat[:, :, 2]  # (K, 3) unit axis
    t0, rel = _near(o, d, pos)
    oa = rel + hl[..., None] * ax[:, None, :]  # ray point minus end a (= pos - hl*ax)
    baba = (2 * hl) ** 2
    bard = 2 * hl * _dot(ax[:, None, :], d[None])
    baoa = 2 * hl * _dot(ax[:, None, :], oa)
    rdoa = _dot(d[None], oa)
    oaoa = _dot(oa, oa)
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    safe_qa = jnp.where(jnp.abs(qa) > 1e-20, qa, 1e-20)
    tb = (-qb - jnp.sqrt(jnp.maximum(h, 0.0))) / safe_qa
    y = baoa + tb * bard
    body = (h >= 0) & (y > 0) & (y < baba) & (jnp.abs(qa) > 1e-20)
    if caps:
        # Sphere at the nearer end.
        oc = jnp.where((y <= 0)[..., None], oa, oa - 2 * hl[..., None] * ax[:, None, :])
        b2 = _dot(d[None], oc)
        h2 = b2 * b2 - (_dot(oc, oc) - r * r)
        tc = -b2 - jnp.sqrt(jnp.maximum(h2, 0.0))
        end = (h2 >= 0) & (h >= 0)
    else:
        # Flat disc at the end the ray crosses first.
        safe_bard = jnp.where(jnp.abs(bard) > 1e-20, bard, 1e-20)
        tc = (jnp.where(y < 0, 0.0, baba) - baoa) / safe_bard
        end = (jnp.abs(qb + qa * tc) < jnp.sqrt(jnp.maximum(h, 0.0))) & (h >= 0)
    tl = jnp.where(body, tb, jnp.where(end, tc, _INF))
    t = t0 + tl
    return jnp.where(jnp.isfinite(tl) & (t > 0), t, _INF)


def _box(o, d, pos, mat, size):
    ol = jnp.einsum("kji,kj->ki", mat, o - pos)[:, None, :]  # (K, 1, 3) origin in box frame
    dl = jnp.einsum("kji,nj->kni", mat, d)  # (K, N, 3)
    inv = 1.0 / jnp.where(jnp.abs(dl) > 1e-12, dl, 1e-12)
    s = size[:, None, :]
    t1, t2 = (-s - ol) * inv, (s - ol) * inv
    tmin = jnp.max(jnp.minimum(t1, t2), -1)
    tmax = jnp.min(jnp.maximum(t1, t2), -1)
    return jnp.where((tmax >= tmin) & (tmin > 0), tmin, _INF)


def _plane(o, d, pos, mat, size):
    n = mat[:, :, 2]
    den = _dot(n[:, None, :], d[None])
    safe = jnp.where(jnp.abs(den) > 1e-12, den, 1e-12)
    t = _dot(n, pos - o)[:, None] / safe
    p = o + t[..., None] * d[None] - pos[:, None, :]
    lx, ly = _dot(p, mat[:, None, :, 0]), _dot(p, mat[:, None, :, 1])
    hx, hy = size[:, None, 0], size[:, None, 1]
    inside = ((hx <= 0) | (jnp.abs(lx) <= hx)) & ((hy <= 0) | (jnp.abs(ly) <= hy))
    return jnp.where((t > 0) & inside & (jnp.abs(den) > 1e-12), t, _INF)


def intersect(gtype: int, o, d, pos, mat, size):
    """Hit distances (K, N) of N rays with K primitives of one type (``inf``: miss)."""
    if gtype == SPHERE:
        return _sphere(o, d, pos, mat, size)
    if gtype == CAPSULE:
        return _capsule(o, d, pos, mat, size, caps=True)
    if gtype == CYLINDER:
        return _capsule(o, d, pos, mat, size, caps=False)
    if gtype == BOX:
        return _box(o, d, pos, mat, size)
    if gtype == PLANE:
        return _plane(o, d, pos, mat, size)
    raise ValueError(f"geom type {gtype} is not supported by the ray caster")


def normal(gtype: int, p, pos, mat, size):
    """Unit outward normals (N, 3) at points p (N, 3) on per-point primitives of one type."""
    rel = p - pos
    if gtype == SPHERE:
        n = rel
    elif gtype in (CAPSULE, CYLINDER):
        ax = mat[..., 2]
        h = _dot(rel, ax)
        hl = size[..., 1]
        n = rel - jnp.clip(h, -hl, hl)[..., None] * ax
        if gtype == CYLINDER:
            on_cap = jnp.abs(h) >= hl * (1 - 1e-4)
            n = jnp.where(on_cap[..., None], jnp.sign(h)[..., None] * ax, n)
    elif gtype == BOX:
        loc = jnp.einsum("nji,nj->ni", mat, rel) / jnp.maximum(size, 1e-9)
        a = jnp.argmax(jnp.abs(loc), -1)
        nl = jnp.where(jnp.arange(3) == a[..., None], jnp.sign(loc), 0.0)
        n = jnp.einsum("nij,nj->ni", mat, nl)
    elif gtype == PLANE:
        n = mat[..., 2]
    else:
        raise ValueError(f"geom type {gtype} is not supported by the ray caster")
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-12)

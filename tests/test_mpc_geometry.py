"""Segment/capsule distance against a brute-force grid and hand-worked cases.

Compared: ``mpc.segment_distance`` with (a) the minimum over a 301 x 301 grid
of segment parameters in numpy (the closed form must be <= the grid minimum
and within the grid's resolution of it), (b) hand-worked distances for
parallel, crossing, collinear and degenerate segments; gradients with
central finite differences in float64, and finiteness in every degenerate
configuration.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mpc

jax.config.update("jax_platforms", "cpu")


def _grid_min(p0, p1, q0, q1, n=301):
    s = np.linspace(0, 1, n)
    P = p0 + s[:, None] * (p1 - p0)
    Q = q0 + s[:, None] * (q1 - q0)
    return np.sqrt(((P[:, None] - Q[None]) ** 2).sum(-1)).min()


def test_random_segments_match_grid():
    rng = np.random.default_rng(0)
    f = jax.jit(jax.vmap(mpc.segment_distance))
    pts = rng.normal(size=(40, 4, 3)).astype(np.float32)
    # some near-parallel pairs and some degenerate ones
    pts[:8, 3] = pts[:8, 2] + (pts[:8, 1] - pts[:8, 0]) * 0.7 + 1e-4
    pts[8:12, 1] = pts[8:12, 0]
    d = np.asarray(f(*[jnp.asarray(pts[:, k]) for k in range(4)]))
    for i in range(len(pts)):
        p0, p1, q0, q1 = pts[i].astype(np.float64)
        g = _grid_min(p0, p1, q0, q1)
        h = (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / 300
        assert d[i] <= g + 1e-5, i
        assert d[i] >= g - h - 1e-5, i


@pytest.mark.parametrize(
    "seg,expected",
    [
        (([0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]), 1.0),  # parallel, overlapping
        (([0, 0, 0], [1, 0, 0], [2, 2, 0], [3, 2, 0]), np.sqrt(5.0)),  # parallel, apart
        (([0, 0, 0], [1, 0, 0], [0.5, -1, 0], [0.5, 1, 0]), 0.0),  # crossing
        (([0, 0, 0], [1, 0, 0], [0.5, -1, 2], [0.5, 1, 2]), 2.0),  # skew
        (([0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]), 1.0),  # collinear
        (([0, 0, 0], [0, 0, 0], [1, 1, 0], [1, 1, 0]), np.sqrt(2.0)),  # two points
        (([0, 3, 0], [0, 3, 0], [-1, 0, 0], [1, 0, 0]), 3.0),  # point to segment
    ],
)
def test_hand_worked(seg, expected):
    a = [jnp.asarray(v, jnp.float32) for v in seg]
    assert float(mpc.segment_distance(*a)) == pytest.approx(expected, abs=1e-6)
    # symmetric in the two segments
    assert float(mpc.segment_distance(a[2], a[3], a[0], a[1])) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(
    "seg",
    [
        ([0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]),
        ([0, 0, 0], [1, 0, 0], [0.3, 0.2, 0.1], [0.8, 0.2, 0.1]),
        ([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]),
        ([0, 0, 0], [1, 0, 0], [0.5, -1, 0], [0.5, 1, 0]),
        ([0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0]),
    ],
)
def test_gradients_finite_everywhere(seg):
    a = [jnp.asarray(v, jnp.float32) for v in seg]
    g = jax.grad(lambda *x: mpc.segment_distance(*x), argnums=(0, 1, 2, 3))(*a)
    assert all(np.all(np.isfinite(np.asarray(v))) for v in g)
    h = jax.hessian(lambda p: mpc.segment_distance(p, a[1], a[2], a[3]))(a[0])
    assert np.all(np.isfinite(np.asarray(h)))


def test_gradient_matches_finite_differences_parallel():
    """Parallel segments: the closest-point parameters jump, the gradient must not."""
    with jax.enable_x64(True):
        a = [
            jnp.asarray(v, jnp.float64)
            for v in ([0, 0, 0], [1, 0, 0], [0.2, 1, 0.5], [0.7, 1, 0.5])
        ]
        f = lambda q: mpc.segment_distance(a[0], a[1], q, a[3])
        g = np.asarray(jax.grad(f)(a[2]))
        eps = 1e-6
        fd = [(f(a[2].at[k].add(eps)) - f(a[2].at[k].add(-eps))) / (2 * eps) for k in range(3)]
        # x moves along the axis (distance locally constant); y, z move off it
        np.testing.assert_allclose(g, np.asarray(fd), atol=1e-6)


def test_capsule_and_instrument():
    a0, a1 = jnp.array([0.0, 0, 0]), jnp.array([1.0, 0, 0])
    b0, b1 = jnp.array([0.0, 1, 0]), jnp.array([1.0, 1, 0])
    d = mpc.capsule_distance(a0, a1, 0.1, b0, b1, 0.2)
    assert float(d) == pytest.approx(0.7, abs=1e-6)
    cap = mpc.instrument_capsule(a0, a1)
    assert cap.shape == (2, 3)
    np.testing.assert_array_equal(np.asarray(cap), [[0, 0, 0], [1, 0, 0]])

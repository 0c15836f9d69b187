"""Waypoints (SARAS paper, section V-B) against a hand-worked case and numpy.

Compared: (a) a hand-worked geometry where the circle point nearest to the
trocar is known exactly; (b) random blocked geometries against an analytic
numpy reference (nearest point of the continuous circle to the trocar, then
orthogonal projection onto the plane through trocar, tip and goal): the
16-sample answer must lie within the chord of one sample spacing of it, and on
the plane; (c) free paths, where the goal must come back unchanged.
"""

import jax
import jax.numpy as jnp
import numpy as np

import mpc

WAYPOINT = jax.jit(mpc.waypoint)


def _ref_waypoint(trocar, tip, goal, obst, radius):
    # centre: point of the obstacle axis nearest to the tip path (fine grid)
    s = np.linspace(0, 1, 801)
    path = tip + s[:, None] * (goal - tip)
    axis = obst[0] + s[:, None] * (obst[1] - obst[0])
    d = ((path[:, None] - axis[None]) ** 2).sum(-1)
    center = axis[np.unravel_index(d.argmin(), d.shape)[1]]
    u = (obst[1] - obst[0]) / np.linalg.norm(obst[1] - obst[0])
    r = trocar - center
    r = r - (r @ u) * u
    q = center + radius * r / np.linalg.norm(r)
    n = np.cross(goal - tip, trocar - tip)
    n /= np.linalg.norm(n)
    return q - ((q - tip) @ n) * n, n


def test_hand_worked_waypoint():
    trocar = jnp.array([0.0, 0.0, 0.1])
    tip, goal = jnp.array([-0.03, 0.0, 0.0]), jnp.array([0.03, 0.0, 0.0])
    obstacle = jnp.array([[0.0, 0.1, 0.0], [0.0, -0.02, 0.0]])  # crosses the path
    w, blocked = WAYPOINT(trocar, tip, goal, obstacle, jnp.float32(0.02))
    assert bool(blocked)
    np.testing.assert_allclose(np.asarray(w), [0.0, 0.0, 0.02], atol=1e-7)


def test_free_path_returns_goal():
    trocar = jnp.array([0.0, 0.0, 0.1])
    tip, goal = jnp.array([-0.03, 0.0, 0.0]), jnp.array([0.03, 0.01, 0.0])
    obstacle = jnp.array([[0.0, 0.2, 0.1], [0.0, 0.08, 0.0]])
    w, blocked = WAYPOINT(trocar, tip, goal, obstacle, jnp.float32(0.02))
    assert not bool(blocked)
    np.testing.assert_array_equal(np.asarray(w), np.asarray(goal))


def test_random_blocked_against_reference():
    rng = np.random.default_rng(1)
    f = jax.jit(jax.vmap(lambda t, a, b, o: mpc.waypoint(t, a, b, o, jnp.float32(0.015))))
    n = 32
    tip = rng.uniform(-0.04, -0.02, (n, 3)) * [1, 1, 0.2]
    goal = -tip + rng.normal(scale=0.003, size=(n, 3))
    trocar = rng.normal(scale=0.02, size=(n, 3)) + [0, 0, 0.12]
    mid = 0.5 * (tip + goal) + rng.normal(scale=0.002, size=(n, 3))
    direc = rng.normal(size=(n, 3))
    direc /= np.linalg.norm(direc, axis=1, keepdims=True)
    obst = np.stack([mid + 0.1 * direc, mid - 0.03 * direc], axis=1)
    w, blocked = f(*[jnp.asarray(a, jnp.float32) for a in (trocar, tip, goal, obst)])
    w, blocked = np.asarray(w), np.asarray(blocked)
    assert blocked.all()  # every path passes ~2 mm from the obstacle axis
    chord = 2 * 0.015 * np.sin(np.pi / 16)
    for i in range(n):
        ref, normal = _ref_waypoint(trocar[i], tip[i], goal[i], obst[i], 0.015)
        assert np.linalg.norm(w[i] - ref) <= chord + 1e-4, i
        assert abs((w[i] - tip[i]) @ normal) < 1e-6  # on the plane of motion


def test_waypoint_gradient_finite():
    trocar = jnp.array([0.0, 0.0, 0.1])
    tip = jnp.array([-0.03, 0.0, 0.0])
    obstacle = jnp.array([[0.0, 0.1, 0.0], [0.0, -0.02, 0.0]])
    jac = jax.jit(jax.jacobian(lambda gl: mpc.waypoint(trocar, tip, gl, obstacle, 0.02)[0]))
    g = jac(jnp.array([0.03, 0.0, 0.0]))
    assert np.all(np.isfinite(np.asarray(g)))

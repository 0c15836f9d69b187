"""Safety by construction of ``mpc.solve``: hypothesis over random geometry.

Compared: the returned first velocity against the bound alpha * u_max (and
alpha * rot_max); the next state's capsule distance, recomputed with the
independent numpy grid distance of ``test_mpc_geometry``, against d_s when the
start is feasible; NaN and out-of-range inputs against the documented zero
command and flag.
"""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import mpc

CFG = mpc.MPCConfig(horizon=6, iterations=30)
SOLVE = jax.jit(lambda s, x, g, a, o, t, prm: mpc.solve(CFG, s, x, g, a, o, t, prm))
STATE = mpc.init(CFG, jnp.zeros(4))

coord = st.floats(-0.03, 0.03, allow_nan=False)
vec3 = st.tuples(coord, coord, coord)


def _grid_seg_dist(p0, p1, q0, q1, n=401):
    s = np.linspace(0, 1, n)
    P = p0 + s[:, None] * (p1 - p0)
    Q = q0 + s[:, None] * (q1 - q0)
    return np.sqrt(((P[:, None] - Q[None]) ** 2).sum(-1)).min()


@settings(max_examples=40, deadline=None)
@given(
    tip=vec3, goal=vec3, otip=vec3, otroc=vec3,
    alpha=st.floats(0.0, 1.0), u_max=st.floats(0.001, 0.1),
    theta=st.floats(-3, 3), w_eff=st.floats(0.0, 100.0),
)  # fmt: skip
def test_bound_and_distance(tip, goal, otip, otroc, alpha, u_max, theta, w_eff):
    trocar = np.array([0.0, 0.0, 0.12])
    obst = np.array([np.array(otroc) + [0.0, 0.1, 0.1], otip])
    x = jnp.array([*tip, theta], jnp.float32)
    g = jnp.array([*goal, -theta], jnp.float32)
    prm = CFG.params().replace(u_max=jnp.float32(u_max), w_effort=jnp.float32(w_eff))
    _, u, info = SOLVE(STATE, x, g, jnp.float32(alpha), jnp.asarray(obst, jnp.float32),
                       jnp.asarray(trocar, jnp.float32), prm)  # fmt: skip
    u = np.asarray(u)
    assert np.all(np.isfinite(u))
    assert np.linalg.norm(u[:3]) <= alpha * u_max * (1 + 1e-6) + 1e-12
    assert abs(u[3]) <= alpha * CFG.rot_max * (1 + 1e-6) + 1e-12
    radii = CFG.radius_own + CFG.radius_obstacle
    d0 = _grid_seg_dist(trocar, np.asarray(tip, np.float64), obst[0], obst[1]) - radii
    if bool(info.feasible):
        assert d0 >= CFG.d_s - 1e-4  # agrees with the grid reference
        nxt = np.asarray(tip) + CFG.dt * u[:3]
        d1 = _grid_seg_dist(trocar, nxt, obst[0], obst[1]) - radii
        assert float(info.next_distance) >= CFG.d_s - 1e-7
        assert d1 >= CFG.d_s - 1e-4  # grid resolution ~0.3 mm / 400
    else:
        assert float(info.next_distance) >= float(info.distance) - 1e-7  # never closer


@settings(max_examples=25, deadline=None)
@given(
    which=st.sampled_from(["x", "goal", "alpha", "obst", "trocar", "u_max", "w_pos"]),
    bad=st.sampled_from([np.nan, np.inf, -np.inf, -0.5, 1.5]),
)
def test_bad_inputs_give_zero_and_flag(which, bad):
    x = jnp.array([0.0, 0.0, 0.0, 0.0])
    g = jnp.array([0.01, 0.0, 0.0, 0.0])
    alpha = jnp.float32(0.7)
    obst = jnp.array([[0.1, 0.1, 0.1], [0.05, 0.05, 0.0]])
    trocar = jnp.array([0.0, 0.0, 0.12])
    prm = CFG.params()
    finite_only = which in ("x", "goal", "obst", "trocar")
    if finite_only and np.isfinite(bad):
        bad = np.nan  # coordinates have no range
    if which == "x":
        x = x.at[1].set(bad)
    elif which == "goal":
        g = g.at[3].set(bad)
    elif which == "alpha":
        alpha = jnp.float32(bad)
    elif which == "obst":
        obst = obst.at[1, 2].set(bad)
    elif which == "trocar":
        trocar = trocar.at[0].set(bad)
    elif which == "u_max":
        prm = prm.replace(u_max=jnp.float32(-abs(bad) if np.isfinite(bad) else bad))
    else:
        prm = prm.replace(w_pos=jnp.float32(-abs(bad) if np.isfinite(bad) else bad))
    state, u, info = SOLVE(STATE, x, g, alpha, obst, trocar, prm)
    np.testing.assert_array_equal(np.asarray(u), 0.0)
    assert int(info.flag) & mpc.FLAG_INVALID_INPUT
    assert not bool(info.feasible)
    assert np.all(np.isfinite(np.asarray(state.u_plan))) and np.all(
        np.isfinite(np.asarray(state.dual))
    )


def test_zero_confidence_stops():
    x, g = jnp.zeros(4), jnp.array([0.02, 0.0, 0.0, 1.0])
    obst = jnp.array([[0.1, 0.1, 0.1], [0.05, 0.05, 0.0]])
    _, u, info = SOLVE(STATE, x, g, jnp.float32(0.0), obst, jnp.array([0.0, 0, 0.12]), CFG.params())
    np.testing.assert_array_equal(np.asarray(u), 0.0)
    assert int(info.flag) & mpc.FLAG_INVALID_INPUT == 0


def test_closed_loop_keeps_safety_distance():
    """The obstacle sits on the straight path: the loop must go round, never within d_s."""
    cfg = mpc.MPCConfig(horizon=8, iterations=40)
    trocar = jnp.array([0.0, 0.0, 0.1])
    x0 = jnp.array([-0.03, 0.0, 0.0, 0.0])
    goal = jnp.array([0.03, 0.0, 0.0, 0.0])
    obst = jnp.array([[0.0, 0.1, 0.02], [0.0, -0.01, 0.0]])

    def tick(carry, _):
        s, x = carry
        s, u, info = mpc.solve(cfg, s, x, goal, 1.0, obst, trocar)
        return (s, x + cfg.dt * u), info.distance

    (_, xf), dists = jax.jit(
        lambda: jax.lax.scan(tick, (mpc.init(cfg, x0), x0), None, length=150)
    )()
    assert float(jnp.min(dists)) >= cfg.d_s - 1e-6
    # it goes round (the waypoint lifts it over the obstacle) and arrives
    assert float(jnp.linalg.norm(xf[:3] - goal[:3])) < 1e-3


def test_holding_arm_yields_to_an_approaching_obstacle():
    """The loop's ``yield_alpha`` (a stopped arm that yields): goal = the current tip.

    An obstacle instrument sweeps across a holding arm's tip at 8 mm/s. Compared:
    with alpha = 0 the command is exactly zero every tick (the paper's stop) and
    the distance falls below d_s; with alpha = 0.5 the arm moves only while the
    obstacle is near, keeps d_s against the independent grid distance, and
    every command respects |u| <= alpha * u_max.
    """
    cfg = mpc.MPCConfig(horizon=8, iterations=40)
    trocar = jnp.array([0.0, 0.0, 0.12])
    x0 = jnp.array([0.0, 0.0, 0.0, 0.0])
    otroc = jnp.array([0.0, 0.12, 0.1])
    v_obst = 0.008  # slower than alpha * u_max = 0.015 m/s: yielding is feasible

    def run(alpha):
        def tick(carry, k):
            s, x = carry
            otip = jnp.array([-0.03 + v_obst * cfg.dt * k, 0.0, 0.0])
            otip_next = otip + jnp.array([v_obst * cfg.dt, 0.0, 0.0])  # predicted
            obst = jnp.stack([jnp.stack([otroc, otip]), jnp.stack([otroc, otip_next])])
            s, u, _ = mpc.solve(cfg, s, x, x, alpha, obst, trocar)
            x_next = x + cfg.dt * u
            return (s, x_next), (u, x_next, otip_next)

        ticks = jnp.arange(120.0)
        return jax.jit(lambda: jax.lax.scan(tick, (mpc.init(cfg, x0), x0), ticks)[1])()

    radii = cfg.radius_own + cfg.radius_obstacle
    for alpha in (0.0, 0.5):
        u, xs, otips = (np.asarray(a, np.float64) for a in run(jnp.float32(alpha)))
        d = np.array([
            _grid_seg_dist(np.asarray(trocar), x[:3], np.asarray(otroc), o) - radii
            for x, o in zip(xs, otips)
        ])  # fmt: skip
        speed = np.linalg.norm(u[:, :3], axis=1)
        assert np.all(speed <= alpha * cfg.u_max * (1 + 1e-6) + 1e-12)
        if alpha == 0.0:
            np.testing.assert_array_equal(u, 0.0)
            assert d.min() < cfg.d_s  # the obstacle runs into the stopped arm
        else:
            assert d.min() >= cfg.d_s - 1e-4  # grid resolution
            assert speed[:5].max() < 1e-6  # the obstacle is still far: the arm holds
            assert speed.max() > 0.1 * alpha * cfg.u_max  # it yielded

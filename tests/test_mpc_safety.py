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


def _pursuit(cfg, alpha, x0, goal, trocar, otroc, otip0, v_bar, ticks=120, n_sub=32):
    """A surgeon whose tip moves straight at the arm's tip at exactly ``v_bar`` (direction
    fixed within each step), against the MPC. Returns per tick the command, the stated
    bound, the certification and the distance along the path (both instruments
    sub-sampled ``n_sub`` times within the step, analytic segment distance)."""
    s_grid = jnp.linspace(0.0, cfg.dt, n_sub + 1)

    def tick(carry, _):
        st_, x, otip = carry
        obst = jnp.stack([otroc, otip])
        st_, u, info = mpc.solve(cfg, st_, x, goal, alpha, obst, trocar)
        to_arm = x[:3] - otip
        v_o = v_bar * to_arm / jnp.linalg.norm(to_arm)
        path = jax.vmap(
            lambda s: mpc.own_distance(cfg, trocar, x[:3] + s * u[:3],
                                       jnp.stack([otroc, otip + s * v_o])[None])
        )(s_grid)  # fmt: skip
        return (st_, x + cfg.dt * u, otip + cfg.dt * v_o), (u, info.bound, info.feasible, path)

    init = (mpc.init(cfg, x0), x0, otip0)
    return jax.jit(lambda: jax.lax.scan(tick, init, None, length=ticks)[1])()


def test_surgeon_at_v_bar_never_breaks_d_s():
    """The reachable-set filter: a surgeon tip that runs at the arm at v_bar (20 mm/s),
    against a stopped arm (alpha 0, evasion at 60 mm/s) and a moving one (alpha 1, its
    goal past the surgeon). Compared against the distance along the path, sub-sampled 32
    times per step with both instruments moving: never below d_s, every step certified,
    and |u| within the stated bound of each step. Without the surgeon model (v_obstacle
    0, no evasion: the filter of a static obstacle) the same surgeon breaks d_s."""
    v_bar = 0.02
    trocar = jnp.array([0.0, 0.0, 0.12])
    otroc = jnp.array([0.0, 0.12, 0.1])
    x0 = jnp.array([0.0, 0.0, 0.0, 0.0])
    otip0 = jnp.array([-0.03, 0.01, 0.0])
    safe = mpc.MPCConfig(horizon=8, iterations=40, dt=0.02, v_obstacle=v_bar, v_evade=0.06)
    for alpha, goal in ((0.0, x0), (1.0, jnp.array([-0.04, 0.0, 0.0, 0.0]))):
        u, bound, cert, path = (np.asarray(a) for a in _pursuit(
            safe, jnp.float32(alpha), x0, goal, trocar, otroc, otip0, v_bar))  # fmt: skip
        speed = np.linalg.norm(u[:, :3], axis=1)
        assert cert.all()
        assert path.min() >= safe.d_s - 1e-6, (alpha, path.min())
        assert np.all(speed <= bound + 1e-7)
        assert speed.max() > 0.5 * v_bar  # it moved away (alpha 0: it retreated)
    static = mpc.MPCConfig(horizon=8, iterations=40, dt=0.02)
    path = np.asarray(_pursuit(static, jnp.float32(0.0), x0, x0, trocar, otroc, otip0, v_bar)[3])
    assert path.min() < static.d_s


def test_stopped_arm_retreats_at_its_own_bound():
    """alpha = 0 (Error/UserInput): the arm holds its goal (the current tip) while the
    surgeon is far (zero command), then retreats at no more than v_evade, whatever the
    confidence; with v_evade = 0 the command stays exactly zero (the paper's stop)."""
    v_bar = 0.01
    trocar = jnp.array([0.0, 0.0, 0.12])
    otroc = jnp.array([0.0, 0.12, 0.1])
    x0 = jnp.zeros(4)
    otip0 = jnp.array([-0.04, 0.0, 0.0])
    cfg = mpc.MPCConfig(horizon=8, iterations=40, dt=0.02, v_obstacle=v_bar, v_evade=0.02)
    u, bound, cert, path = (np.asarray(a) for a in _pursuit(
        cfg, jnp.float32(0.0), x0, x0, trocar, otroc, otip0, v_bar, ticks=250))  # fmt: skip
    speed = np.linalg.norm(u[:, :3], axis=1)
    assert speed[:5].max() == 0.0  # far: it holds
    assert speed.max() > 0.5 * v_bar  # near: it retreats
    assert np.all(speed <= cfg.v_evade + 1e-9) and cert.all()
    assert path.min() >= cfg.d_s - 1e-6
    stop = mpc.MPCConfig(horizon=8, iterations=40, dt=0.02, v_obstacle=v_bar)
    u = np.asarray(_pursuit(stop, jnp.float32(0.0), x0, x0, trocar, otroc, otip0, v_bar)[0])
    np.testing.assert_array_equal(u, 0.0)


@settings(max_examples=30, deadline=None)
@given(tip=vec3, otip=vec3, u=vec3, v_bar=st.floats(0.0, 0.1))
def test_swept_score_bounds_the_distance_along_the_step(tip, otip, u, v_bar):
    """swept_score against the numpy grid distance at 11 instants of the step, the
    surgeon's tip moving at v_bar in 8 directions: the score never exceeds any of them."""
    cfg = mpc.MPCConfig(dt=0.02, v_obstacle=v_bar, n_sweep=4)
    trocar, otroc = jnp.array([0.0, 0.0, 0.12]), jnp.array([0.0, 0.12, 0.1])
    tip, otip, u = (jnp.asarray(a, jnp.float32) for a in (tip, otip, u))
    u = u * 3.0  # up to 0.09 m/s per axis
    score = float(mpc.swept_score(cfg, trocar, tip, u, jnp.stack([otroc, otip])[None]))
    s = np.linspace(0.0, cfg.dt, 11)
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
                     [1, 1, 1], [-1, -1, 0]], np.float64)  # fmt: skip
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radii = cfg.radius_own + cfg.radius_obstacle
    tr, ot = np.asarray(trocar, np.float64), np.asarray(otroc, np.float64)
    for d in dirs:
        dist = [_grid_seg_dist(tr, np.asarray(tip) + t * np.asarray(u), ot,
                               np.asarray(otip) + t * v_bar * d, n=101) - radii
                for t in s]  # fmt: skip
        assert score <= min(dist) + 2e-4  # grid resolution of 101 points on ~0.2 m

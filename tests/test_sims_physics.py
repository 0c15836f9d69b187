"""Physics of the peg-and-ring scene: MJX against MuJoCo C, and the behaviours the task needs.

Compared: ring trajectories of ``mjx.step`` against ``mujoco.mj_step`` on the
same compiled model from the same state, over 300 steps (0.6 s): a ring
falling down the green peg (on its axis), one landing flat on the table, one
landing tilted on the table and one at rest agree to 1 mm throughout (the
non-chaotic regime, where two correct integrators must agree). Rings that hit
a peg top off-axis or land on each other are chaotic (contact order decides
the outcome), so there both engines are only required to reach the same
qualitative end state (rings resting around the peg). The behaviour checks
run the jitted env (MJX) itself.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from sims import layout as L
from sims import scene
from sims.env import PegRingEnv, _guard
from sims.tool_geometry import ring_axis_distance

GREEN = L.PEG_XY[L.PEG_OF_COLOUR["green"]]


def _state(m, starts):
    d = mujoco.MjData(m)
    ids = scene.Ids(m)
    for i, (x, y, z, tilt, yaw) in enumerate(starts):
        a = ids.ring_qpos[i]
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, np.array([tilt, 0.0, yaw]), "xyz")
        d.qpos[a : a + 3] = (x, y, z)
        d.qpos[a + 3 : a + 7] = q
    mujoco.mj_forward(m, d)
    return d, ids


def _both(m, d, ids, n, guard=False):
    ref = []
    dc = mujoco.MjData(m)
    dc.qpos[:], dc.qvel[:] = d.qpos, d.qvel
    for _ in range(n):
        mujoco.mj_step(m, dc)
        ref.append(dc.xpos[ids.ring_body].copy())
    mx = mjx.put_model(m)
    dx = mjx.put_data(m, d)

    def step(d):
        new = mjx.step(mx, d)
        return _guard(d, new) if guard else new

    run = jax.jit(lambda d: jax.lax.scan(lambda d, _: (step(d), d.xpos), d, None, length=n))
    _, xs = run(dx)
    # xpos is computed at the start of each step: MJX's value before step k+1 is C's after step k.
    return np.stack(ref)[:-1], np.asarray(xs)[1:, ids.ring_body]


def test_mjx_matches_mujoco_c_over_500_steps():
    """Compared: ring body positions of MJX (stepped through the env's ``_guard``, the same
    compiled program as the drop test below) and MuJoCo C from the same state, 500 steps."""
    m = scene.load_model()
    starts = [
        (GREEN[0], GREEN[1], 0.040, 0.0, 0.2),  # down the green peg, on axis
        (0.06, 0.0, 0.010, 0.0, 0.0),  # flat onto the table
        (-0.06, 0.0, 0.015, 0.3, 0.5),  # tilted onto the table
        (0.115, -0.025, 0.0015, 0.0, 0.0),  # at rest outside
    ]
    ref, got = _both(m, *_state(m, starts), 500, guard=True)
    err = np.abs(got - ref).max()
    assert np.isfinite(got).all()
    assert err < 1e-3, f"MJX vs MuJoCo C ring positions differ by {err * 1e3:.2f} mm"
    pos = got[-1, 0]
    assert np.linalg.norm(pos[:2] - GREEN) < 0.006 and pos[2] < 0.006


@pytest.mark.parametrize("first_z, second_z", [(0.040, 0.050), (0.0015, L.PEG_HEIGHT + 0.007)])
def test_chaotic_drops_reach_the_same_end_state(first_z, second_z):
    """Two rings dropped round the green peg: together from 4 and 5 cm (the second lands on
    the first as it lands), or the second from the operator's release height onto the first
    at rest. Both arrive at 0.8-1 m/s; with the default critically damped ring-ring contact
    the falling ring sank through the lower one, which was thrown up to 0.8 m (MuJoCo C), and
    the two swapped: the softened pairs (``scene.RING_RING_SOLREF``) must stop it on top."""
    m = scene.load_model()
    starts = [
        (GREEN[0] + 0.002, GREEN[1], first_z, 0.2 * (first_z > 0.01), 0.2),  # off-axis, tilted
        (GREEN[0] - 0.001, GREEN[1] + 0.001, second_z, 0.0, 0.9),  # lands on the first ring
        (0.06, 0.0, 0.0015, 0.0, 0.0),
        (0.115, -0.025, 0.0015, 0.0, 0.0),
    ]
    # Raw mjx.step produced a non-finite state once in this scene (two rings meeting on the
    # peg top); the env steps through sims.env._guard, which is what is checked here.
    ref, got = _both(m, *_state(m, starts), 500, guard=True)
    for traj in (ref, got):
        end = traj[-1]
        for i in (0, 1):  # both rings end around the green peg, stacked within the peg height
            assert np.linalg.norm(end[i, :2] - GREEN) < 0.006 and end[i, 2] < 0.012, end
        # The second ring rests on the first (centres a tube diameter, 3 mm, apart less sag),
        # and the first never jumps once it has landed.
        assert end[1, 2] - end[0, 2] > 0.0025, end
        assert traj[100:, 0, 2].max() < 0.004, traj[100:, 0, 2].max()


def _env_and_state(ring_pos):
    env = PegRingEnv(substeps=25)
    state = jax.jit(env.reset)(jnp.asarray(ring_pos, jnp.float32), jnp.zeros(4))
    return env, state


def _far_rings():
    return np.array(
        [
            [-0.115, 0.025, 0.0016],
            [-0.115, -0.025, 0.0016],
            [0.115, 0.025, 0.0016],
            [0.115, -0.025, 0.0016],
        ]
    )


def test_released_ring_slides_down_peg_and_grasped_ring_follows_tip():
    rings = _far_rings()
    env, s = _env_and_state(rings)
    step = jax.jit(env.step)
    ring = 3  # at (0.115, -0.025): grasp it with the right arm
    rim = np.array([0.115 - L.RING_RADIUS, -0.025, 0.0016])
    s = s.replace(tip=s.tip.at[1, :3].set(jnp.asarray(rim, jnp.float32)))
    close = jnp.zeros((2, 5)).at[0, 4].set(1.0)  # left open, right closes
    for _ in range(4):
        s = step(s, close)
    assert int(s.held[1]) == ring
    # Carry it above the green peg (tip velocity commands) and check it follows the tip.
    goal = np.array([GREEN[0], GREEN[1], 0.045])  # ring centre above the peg
    for _ in range(60):
        off = np.asarray(s.ring_pos[ring] - s.tip[1, :3])
        tgt = goal - off
        v = np.clip((tgt - np.asarray(s.tip[1, :3])) * 4.0, -0.06, 0.06)
        a = close.at[1, :3].set(jnp.asarray(v, jnp.float32))
        s = step(s, a)
        assert np.linalg.norm(np.asarray(s.ring_pos[ring] - s.tip[1, :3]) - off) < 1e-4
    centre = np.asarray(s.ring_pos[ring])
    assert np.linalg.norm(centre[:2] - GREEN) < 0.003, centre
    # Release: the ring falls, slides down the peg and rests around it.
    opened = jnp.ones((2, 5)).at[:, :4].set(0.0)
    for _ in range(30):
        s = step(s, opened)
    assert int(s.held[1]) == -1
    pos = np.asarray(s.ring_pos[ring])
    assert np.linalg.norm(pos[:2] - GREEN) < 0.006 and pos[2] < 0.006, pos
    # A released ring in the open falls and settles flat on the table.
    assert np.all(np.abs(np.asarray(s.ring_pos[:3, 2]) - 0.0015) < 5e-4)


def test_grasp_needs_closing_near_the_rim():
    rings = _far_rings()
    env, s = _env_and_state(rings)
    step = jax.jit(env.step)
    d = np.asarray(ring_axis_distance(s.tip[:, :3], s.ring_pos, s.ring_quat))
    assert d.min() > env.grasp_tol  # tips at home are far from every ring
    s = step(s, jnp.zeros((2, 5)))  # close both grippers in the air
    assert np.all(np.asarray(s.held) == -1)


def test_env_step_is_pure_jittable_and_vmappable():
    env, s = _env_and_state(_far_rings())
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), s)
    a = jnp.zeros((2, 2, 5)).at[1, 0, 0].set(0.02)
    out = jax.jit(jax.vmap(env.step))(batch, a)
    tips = np.asarray(out.tip)
    assert tips[1, 0, 0] > tips[0, 0, 0]  # only scene 1 moved its left tip
    assert np.isfinite(np.asarray(out.data.qpos)).all()


def test_committed_asset_is_the_builder_output():
    """``sims/assets/spartan.xml`` is exactly what ``scene.build_xml`` makes (run ``python -m sims.scene``)."""
    with open(scene.asset_path("spartan")) as f:
        assert f.read() == scene.build_xml("spartan")


def test_bench_sim_bad_parts_exits_2(capsys):
    from jspartan.cli import main

    assert main(["bench", "sim", "--parts", "physics,gpu"]) == 2
    assert "--parts" in capsys.readouterr().err


@pytest.mark.parametrize("opt", ["iterations", "no_such_field=2"])
def test_bench_sim_bad_option_exits_2(opt, capsys):
    from jspartan.cli import main

    assert main(["bench", "sim", "--parts", "physics", "--option", opt]) == 2
    assert "option" in capsys.readouterr().err


def test_env_options_leave_the_shared_model_alone():
    """``PegRingEnv(options=...)`` (the bench's --option) changes its own model only: the
    model of ``scene.load_model`` is shared by every env of the process."""
    env = PegRingEnv(options={"iterations": 2})
    assert env.mj_model.opt.iterations == 2
    assert scene.load_model("spartan").opt.iterations == 4
    assert PegRingEnv().mj_model.opt.iterations == 4


def test_physics_matmuls_ask_for_full_precision():
    """XLA:GPU runs default-precision float32 dots in TF32 on an H100 (seen in the MPC:
    0.076 u_max off). Compared: the precision of every dot in the lowered reset, step and
    physics_step (the physics bench's step)."""
    env = PegRingEnv(substeps=2)
    pos, yaw = jnp.zeros((4, 3)), jnp.zeros(4)
    state = jax.eval_shape(env.reset, pos, yaw)
    for text in (
        jax.jit(env.reset).lower(pos, yaw).as_text(),
        jax.jit(env.step).lower(state, jnp.zeros((2, 5))).as_text(),
        jax.jit(env.physics_step).lower(state.data).as_text(),
    ):
        dots = [ln for ln in text.splitlines() if "dot_general" in ln]
        assert dots and all("HIGHEST" in ln for ln in dots), dots[:2]


def test_masked_solver_loops_match_the_loops():
    """Compared: ``sims.solver_unroll``'s masked loops (unrolled, and as fixed-length scans)
    against ``lax.while_loop`` and MJX's scan-of-cond line-search loop, per element under
    vmap (each element stops at its own count); and that the patch of MJX's solver module is
    undone on exit. (The whole ``mjx.step`` unrolled compiles for ~50 s on CPU: checked by
    hand, identical for 3 steps, then within 7e-5 over 30 contact steps, rounding amplified;
    docs/bench/sim.md.)"""
    from mujoco.mjx._src import solver

    from sims import solver_unroll as U

    def cond(v):
        return (v[0] < v[1]) & (v[2] < 6)

    def body(v):
        return v[0] + 1.5, v[1], v[2] + 1

    init = (jnp.array([0.0, 2.0, 9.0, 1.0]), jnp.array([3.0, 3.0, 3.0, 20.0]), jnp.zeros(4, int))
    ref = jax.vmap(lambda *v: jax.lax.while_loop(cond, body, v))(*init)
    got = jax.vmap(lambda *v: U._unrolled(cond, body, v, 6))(*init)
    fixed = jax.vmap(lambda *v: U._scanned(cond, body, v, 6))(*init)
    scan = jax.vmap(lambda *v: solver._while_loop_scan(cond, body, v, 6))(*init)
    for r, g, f, s in zip(ref, got, fixed, scan):
        assert np.array_equal(r, g) and np.array_equal(s, g) and np.array_equal(f, g)
    saved = (solver.jax, solver._while_loop_scan)
    for mode in U.MODES:
        with U.masked_solver(4, mode):
            assert solver.jax.lax.while_loop is not jax.lax.while_loop
            assert solver.jax.numpy is jax.numpy
        assert (solver.jax, solver._while_loop_scan) == saved
    with pytest.raises(ValueError, match="masked solver mode 'x'"):
        with U.masked_solver(4, "x"):
            pass


def test_a_rejected_step_restores_what_the_next_step_reads():
    """``_guard`` restores only ``sims.env._GUARDED`` on a non-finite step. Compared: the step
    after a rejected one against the step from the previous state with zero velocity and
    warm start (what a select over all of ``Data`` would restore): equal to the bit in
    every array, and finite. The rejected step has NaN in a ring's position and in every
    float array that a step writes (found by poisoning each array of the input: a step that
    returns it finite recomputed it); the inputs and the arrays a step passes through stay
    as they were. A
    ring rests round the green peg and others on the table: contacts and rows are live."""
    from sims.env import _GUARDED

    m = scene.load_model("spartan")
    t = L.RING_TUBE + 1e-4
    rings = [(*GREEN, t + 0.002, 0.0, 0.3), (0.05, -0.03, t, 0, 1), (-0.07, 0, t, 0, 0)]
    d, _ = _state(m, rings + [(0.07, 0.0, t, 0, 0)])
    mx = mjx.put_model(m)
    step = jax.jit(lambda d: mjx.step(mx, d))
    d0 = step(step(mjx.put_data(m, d)))
    assert int(d0._impl.ncon) > 0
    leaves, tree = jax.tree_util.tree_flatten_with_path(d0)
    flat = [x for _, x in leaves]

    def with_nan(i):
        return jax.tree_util.tree_unflatten(tree, flat[:i] + [flat[i] * jnp.nan] + flat[i + 1 :])

    written = [
        i
        for i, (_, x) in enumerate(leaves)
        if jnp.issubdtype(x.dtype, jnp.floating)
        and np.all(np.isfinite(np.asarray(jax.tree_util.tree_leaves(step(with_nan(i)))[i])))
    ]
    assert len(written) > 20
    out = jax.tree_util.tree_leaves(step(d0))
    bad = [o * jnp.nan if i in written else o for i, o in enumerate(out)]
    bad = jax.tree_util.tree_unflatten(tree, bad)
    bad = bad.replace(qpos=bad.qpos.at[3].set(jnp.nan))  # the guard's trigger
    g = jax.jit(_guard)(d0, bad)
    np.testing.assert_array_equal(np.asarray(g.qpos), np.asarray(d0.qpos))
    np.testing.assert_array_equal(np.asarray(g.xpos), np.asarray(d0.xpos))
    assert not np.any(np.asarray(g.qvel)) and not np.any(np.asarray(g.qacc_warmstart))
    zero = jnp.zeros_like(d0.qvel)
    ref = jax.tree_util.tree_leaves(step(d0.replace(qvel=zero, qacc_warmstart=zero)))
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(step(g)), ref):
        name = jax.tree_util.keystr(path)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
        if jnp.issubdtype(a.dtype, jnp.floating):
            assert np.all(np.isfinite(np.asarray(a))), name
    assert all(k in {jax.tree_util.keystr(p[:1]).lstrip(".") for p, _ in leaves} for k in _GUARDED)

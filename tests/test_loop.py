"""Closed loop on CPU (tiny configs, kinematic physics).

Compared against: the velocity bound alpha * u_max itself and the MPC's own
distance function; sims.saras_task.on_target (numpy) for success; the
automaton's fixed state order (Fig. 4); hand-built scenes for the
ground-truth labeller; sims.render.render for the cached-background renderer;
SarasStreamer called directly for the model perception; hand-computed
aggregates for the CLI summary.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mpc
from jspartan import loop as LP
from jspartan import loop_cli
from jspartan import supervisor as SV
from sims import layout as L
from sims import saras_layout as S
from sims import saras_operator_modes as SOM
from sims import saras_scene
from sims import saras_task as T
from sims.kinematic_env import KinematicEnv

# The module fixture is built once, on one worker (conftest.py).
pytestmark = pytest.mark.xdist_group("loop")


@pytest.fixture(scope="module")
def oracle_run():
    cfg = LP.tiny_config()
    cfg.episode_s = 32.0
    cl = LP.ClosedLoop(cfg)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    summ, traj = jax.jit(lambda k: cl.run(k, record=True))(keys)
    return cl, jax.tree_util.tree_map(np.asarray, summ), jax.tree_util.tree_map(np.asarray, traj)


def test_oracle_episodes_deliver_and_respect_bounds(oracle_run):
    """Oracle perception: both adversarial episodes end with the ring on its square
    (numpy on_target on the final state), states in the Fig. 4 order, |u| within the
    stated bound of each tick, which is alpha * u_max unless the MPC evaded (then
    v_evade), and the recorded distance equals the minimum of mpc.own_distance over
    the poses interpolated within each tick (its end pose included)."""
    cl, summ, traj = oracle_run
    assert summ["success"].all() and summ["adversarial"].all()
    for e in range(2):
        modes = traj.mode[e]
        visited = [int(m) for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
        assert visited == [SV.IDLE, SV.GO_TO_RING, SV.GRASP, SV.GO_TO_TARGET, SV.RELEASE, SV.END]
    speed = np.linalg.norm(traj.u[..., :3], axis=-1)
    evading = (traj.flag & mpc.FLAG_EVADING) > 0
    np.testing.assert_allclose(traj.bound[~evading], (traj.alpha * cl.mpc.u_max)[~evading])
    np.testing.assert_allclose(traj.bound[evading], cl.mpc.v_evade)
    assert (speed <= traj.bound + 1e-6).all()
    assert summ["velocity_violations"].sum() == 0
    tip = traj.frame.tip[..., :3]  # (E, T, 2, 3) after each tick
    start = np.broadcast_to(np.asarray(L.TIP_HOME), tip[:, :1].shape)
    prev = np.concatenate([start, tip[:, :-1]], 1)
    f = np.arange(1, LP.PATH_SAMPLES + 1) / LP.PATH_SAMPLES
    sub = prev[:, :, None] + f[None, None, :, None, None] * (tip - prev)[:, :, None]
    obst = np.stack([np.broadcast_to(L.TROCARS[0], sub[..., 0, :].shape), sub[..., 0, :]], -2)
    dist = lambda t, o: mpc.own_distance(cl.mpc, jnp.asarray(L.TROCARS[1]), t, o[None])
    d = jax.vmap(jax.vmap(jax.vmap(dist)))(sub[..., 1, :], obst)
    np.testing.assert_allclose(traj.distance, np.asarray(d).min(-1), atol=1e-6)
    assert (traj.distance <= np.asarray(d)[..., -1] + 1e-7).all()
    np.testing.assert_allclose(summ["min_distance_m"], traj.distance.min(1), atol=1e-7)
    assert (summ["completion_s"] > 5).all() and (summ["completion_s"] < 32).all()


def test_success_matches_numpy_on_target(oracle_run):
    """The loop's success flag agrees with sims.saras_task.on_target on the last pose."""
    cl, summ, traj = oracle_run
    carry, task = jax.vmap(cl.reset)(jax.random.split(jax.random.PRNGKey(3), 2))
    for e in range(2):
        ring = int(task.spec.ring[e])
        last = traj.frame.ring_pos[e, -1, ring]
        ok = T.on_target(last, int(task.spec.colour[e]), int(task.spec.orient[e]))
        assert ok == bool(summ["success"][e])


def test_true_stage_hand_built():
    """Labeller on hand-built scenes: surgeon actions before the exchange, A04 when the MS
    waits there, A05 at the grasp point, A06 when the AS alone holds, A08 after release."""
    spec = SOM.make_spec(0, 0)
    ring = int(spec.ring)
    env = KinematicEnv(50).reset(jnp.zeros((4, 3)).at[ring].set(jnp.array([0.0, 0, 0.045])),
                                    jnp.zeros(4))  # fmt: skip
    g = SOM.goals(spec, env)
    s, a = LP.true_stage(jnp.asarray(0), jnp.asarray(SOM.MS_LIFT), env, spec, g)
    assert (int(s), int(a)) == (0, 1)
    s, a = LP.true_stage(s, jnp.asarray(SOM.MS_AT_EXCH), env, spec, g)
    assert (int(s), int(a)) == (3, 3)
    env = env.replace(tip=env.tip.at[1, :3].set(g.grasp))
    s, a = LP.true_stage(s, jnp.asarray(SOM.MS_AT_EXCH), env, spec, g)
    assert int(a) == 4
    env = env.replace(held=jnp.array([-1, ring], jnp.int32))
    s, a = LP.true_stage(s, jnp.asarray(SOM.MS_OPEN), env, spec, g)
    assert int(a) == 5
    sq = S.square_xy(0)[0]
    env = env.replace(ring_pos=env.ring_pos.at[ring].set(jnp.append(sq, 0.005)))
    g = SOM.goals(spec, env)
    s, a = LP.true_stage(s, jnp.asarray(SOM.MS_HOME), env, spec, g)
    assert int(a) == 6
    env = env.replace(held=jnp.array([-1, -1], jnp.int32))
    s, a = LP.true_stage(s, jnp.asarray(SOM.MS_HOME), env, spec, g)
    assert int(a) == 7 and bool(LP.delivered(env, spec, g))


def test_noisy_perception_statistics():
    """Noisy mode: labels differ from the truth only by one (adjacent actions), burst
    confidences lie in burst_conf, nominal ones in nominal_conf, dropouts below T_l; the
    fraction of perturbed ticks matches the burst process (rate x mean length) within 40%."""
    nc = LP.default_config().noise
    nc.dropout_rate = 0.05
    truth = jnp.asarray(np.random.default_rng(0).integers(0, 8, 4000))

    def body(p, x):
        k, a = x
        p, act, conf = LP._noisy(nc, 0.125, 0.1, p, a, k)
        return p, (act, conf, p[1])

    p0 = (jnp.asarray(0), jnp.asarray(0), jnp.asarray(0), jnp.asarray(1.0))
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    _, (act, conf, kind) = jax.jit(lambda: jax.lax.scan(body, p0, (keys, truth)))()
    act, conf, truth = np.asarray(act), np.asarray(conf), np.asarray(truth)
    assert np.abs(act - truth).max() <= 1
    drop = conf < 0.125
    nominal = (conf >= 0.88) & ~drop
    assert (conf[~drop & ~nominal] >= 0.35 - 1e-6).all() and (conf <= 1.0).all()
    perturbed = 1.0 - nominal.mean() - drop.mean()
    expected = (nc.confuse_rate + nc.dip_rate) * (nc.burst_s + 0.1)
    expected = expected / (1 + expected)  # fraction of time inside bursts
    assert abs(perturbed - expected) < 0.4 * expected


def test_render_frame_matches_renderer():
    """render_frame with the background cached equals sims.render.render (uint8, +-1)."""
    from sims import render as R

    scene = saras_scene.render_scene(1)
    params = R.sample_render_params(jax.random.PRNGKey(1), None, scene).replace(noise_std=0.0)
    env = KinematicEnv().reset(jnp.asarray(np.c_[S.PARK_XY, np.full(4, 0.002)]), jnp.zeros(4))
    env = env.replace(ring_pos=env.ring_pos.at[0].set(jnp.array([0.0, 0.0, 0.03])))
    fr = R.Frame(env.ring_pos, env.ring_quat, env.tip, env.grip)
    bg = R.background(params, 32, 32, scene)
    mine = np.asarray(LP.render_frame(fr, params, bg, 32, 32, scene, params.noise_key))
    ref = np.round(np.asarray(R.render(fr, params, 32, 32, scene=scene)) * 255).astype(int)
    assert np.abs(mine.astype(int) - ref).max() <= 1


def test_model_perception_matches_streamer():
    """Model mode (tiny EdSkResNet, random weights, 32x32): the loop's confidence at the
    first ticks equals SarasStreamer fed the same rendered frames and kinematics."""
    from jspartan.models import saras_tiny_config
    from jspartan.streaming import SarasStreamer

    cfg = LP.tiny_config()
    cfg.perception, cfg.episode_s, cfg.randomize_render = "model", 0.3, False
    mc = saras_tiny_config()
    from configs.saras import render_config

    cl = LP.ClosedLoop(cfg, mc, render_config(32))
    raw = loop_cli.load_variables(mc, "", True)
    v = cl.prepare_variables(raw)
    key = jax.random.PRNGKey(0)
    _, traj = jax.jit(lambda k: cl.episode(k, v, record=True))(key)
    carry, task = cl.reset(key, v)
    # Replay the recorded poses through the streamer directly.
    st = SarasStreamer(cl.streamer.model)
    state = st.init(raw, 1)
    from sims import render as R

    scene = saras_scene.render_scene(int(task.spec.orient))
    env = carry.env
    confs, k = [], cl.k
    for t in range(cl.n_frames):
        fr = R.Frame(env.ring_pos, env.ring_quat, env.tip, env.grip)
        img = np.round(
            np.asarray(
                R.render(
                    fr,
                    task.render,
                    32,
                    32,
                    scene=scene,
                    key=jax.random.fold_in(task.render.noise_key, t),
                )
            )
            * 255
        )
        state, out = st.step(state, jnp.asarray(img, jnp.uint8)[None], LP.kinematics(env)[None])
        confs.append(float(out["confidence"][0]))
        last = (t + 1) * k - 1  # the scene at the next frame: after that frame's last tick
        env = env.replace(ring_pos=jnp.asarray(traj.frame.ring_pos[last]),
                          tip=jnp.asarray(traj.frame.tip[last]),
                          grip=jnp.asarray(traj.frame.grip[last]),
                          ring_quat=jnp.asarray(traj.frame.ring_quat[last]))  # fmt: skip
    # Perception runs once per frame and its output is held for the frame's ticks.
    conf = np.asarray(traj.confidence).reshape(cl.n_frames, k)
    np.testing.assert_array_equal(conf, conf[:, :1].repeat(k, 1))
    np.testing.assert_allclose(conf[:, 0], confs, atol=2e-3)


def test_model_row_never_reads_ground_truth(monkeypatch):
    """Model perception (tiny EdSkResNet, random weights: its confidence sits in the
    UserInput band, so the surgeon is asked and answers within the episode): the
    commands and automaton states are the same when the scene's ground-truth action is
    replaced by another one (the labeller scrambled), i.e. the loop never reads it."""
    from configs.saras import render_config
    from jspartan.models import saras_tiny_config

    cfg = LP.tiny_config()
    cfg.perception, cfg.episode_s, cfg.randomize_render = "model", 4.0, False
    mc = saras_tiny_config()
    raw = loop_cli.load_variables(mc, "", True)
    key = jax.random.PRNGKey(1)

    def run():
        cl = LP.ClosedLoop(cfg, mc, render_config(32))
        v = cl.prepare_variables(raw)
        _, traj = jax.jit(lambda k: cl.episode(k, v, record=True))(key)
        return jax.tree_util.tree_map(np.asarray, traj)

    ref = run()
    true_stage = LP.true_stage
    scrambled = lambda *a: (lambda st, act: (st, (act + 4) % 8))(*true_stage(*a))
    monkeypatch.setattr(LP, "true_stage", scrambled)
    other = run()
    assert (other.true_action != ref.true_action).all()  # the ground truth did change
    assert (ref.mode == SV.USER_INPUT).any() or (ref.mode == SV.ERROR).any()
    assert (np.diff(ref.mode) != 0).sum() >= 2  # it was stopped and answered
    np.testing.assert_array_equal(other.mode, ref.mode)
    np.testing.assert_array_equal(other.u, ref.u)


def test_aggregate_hand_computed():
    """CLI summary of three hand-made episodes."""
    s = {
        "success": np.array([True, False, True]),
        "completion_s": np.array([10.0, np.nan, 20.0]),
        "min_distance_m": np.array([0.006, 0.003, 0.009]),
        "velocity_violations": np.array([0, 0, 0]),
        "distance_violations": np.array([0, 1, 0]),
        "distance_violations_raw": np.array([0, 3, 0]),
        "infeasible_ticks": np.array([0, 2, 0]),
        "error_events": np.array([1, 0, 0]),
        "user_input_events": np.array([0, 2, 1]),
        "adversarial": np.array([True, True, False]),
    }
    out = loop_cli.aggregate(s)
    assert out["success_rate"] == pytest.approx(2 / 3)
    assert out["completion_s_median"] == 15.0 and out["completion_s_p95"] == pytest.approx(19.5)
    assert out["min_distance_m"] == 0.003 and out["distance_violations"] == 1
    assert out["distance_violations_raw"] == 3 and out["user_input_events"] == 3
    assert out["error_events"] == 1 and out["adversarial_episodes"] == 2


def test_instrument_distance_as_built_against_sampled_points():
    """The jaws-included diagnostic distance against a numpy brute force: 201 points on
    each of the six capsule axes (two shafts, four jaws along tool_poses' jaw axes),
    minus the radii, for tips 15 mm apart with open and closed jaws."""
    from sims import tool_geometry as TG

    tip = jnp.array([[-0.008, 0.0, 0.05, 0.3], [0.007, 0.002, 0.052, -0.2]])
    for grip in (jnp.ones(2), jnp.zeros(2)):
        _, q = TG.tool_poses(tip, grip)
        dirs = np.asarray(LP.jaw_rotate(q), np.float64)
        t = np.asarray(tip, np.float64)[:, :3]
        s = np.linspace(0.0, 1.0, 201)[:, None]
        segs = []
        for a in range(2):
            segs.append([(L.TROCARS[a] + s * (t[a] - L.TROCARS[a]), L.SHAFT_RADIUS)] + [
                (t[a] + s * L.JAW_LENGTH * dirs[a, j], L.JAW_RADIUS) for j in range(2)])  # fmt: skip
        ref = min(
            np.sqrt(((p[:, None] - q_[None]) ** 2).sum(-1)).min() - r - rq
            for p, r in segs[S.AS_ARM] for q_, rq in segs[S.MS_ARM]
        )  # fmt: skip
        got = float(LP.instrument_distance(tip, grip))
        assert abs(got - ref) < 2e-4, (got, ref)  # the brute force's resolution

"""Tests of the JAX ray-cast renderer (sims.render) and the MuJoCo video export.

References: MuJoCo's OpenGL renderer (``mujoco.Renderer``, EGL) on the same
model, camera and state -- its segmentation image, mapped from geom ids to
object classes, must agree with ``render_ids`` per pixel; its RGB image must
be close to ``render``'s with nominal parameters. The camera randomisation is
checked against the cone it promises, vmap against per-item calls, and the
video's frame interpolation against hand-worked weights.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from sims import layout as L  # noqa: E402
from sims import render as RD  # noqa: E402
from sims import rotations as Rot  # noqa: E402
from sims import scene as S  # noqa: E402
from sims._render_scene import build_scene  # noqa: E402
from sims.export_video import interpolate_frames, mj_data_from_frame, render_video_mujoco  # noqa: E402


def _frame(variant: int = 0) -> RD.Frame:
    """Hand-placed states: rings on pegs, tilted, in the air; tools over the board."""
    rp = np.array(
        [[*L.PEG_XY[0], 0.006], [*L.PEG_XY[5], 0.0016], [0.0, 0.0, 0.04], [0.03, -0.01, 0.0016]],
        np.float32,
    )
    tilt = np.array([0.0, 0.25, 1.1, 0.0], np.float32) + 0.3 * variant
    rq = Rot.quat_mul(
        Rot.yaw(jnp.array([0.1, 0.5, 0.9, 1.3]) + variant),
        Rot.axis_angle(jnp.tile(jnp.array([1.0, 0.0, 0.0]), (4, 1)), jnp.asarray(tilt)),
    )
    tip = np.array([[-0.02, 0.0, 0.045, 0.3], [0.03, -0.01, 0.02, -0.4]], np.float32)
    tip[:, 0] += 0.01 * variant
    rp[2, 1] -= 0.01 * variant
    return RD.Frame(
        jnp.asarray(rp), rq, jnp.asarray(tip), jnp.array([1.0, 0.2]) * (1 - 0.3 * variant)
    )


def _mujoco_images(m, frame, params, h, w):
    """MuJoCo's (segmentation geom ids, RGB) with its camera set to ``params``' camera."""
    m.cam_pos[0] = np.asarray(params.cam_pos)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(params.cam_mat, np.float64).reshape(-1))
    m.cam_quat[0] = q
    d = mujoco.MjData(m)
    mj_data_from_frame(
        m, d, *(np.asarray(x) for x in (frame.ring_pos, frame.ring_quat, frame.tip, frame.grip))
    )
    with mujoco.Renderer(m, h, w) as r:
        r.update_scene(d, "endoscope")
        rgb = r.render().astype(np.float32) / 255.0
        r.enable_segmentation_rendering()
        r.update_scene(d, "endoscope")
        seg = r.render()
    assert (seg[..., 1][seg[..., 0] >= 0] == int(mujoco.mjtObj.mjOBJ_GEOM)).all()
    return seg[..., 0], rgb


def _classes(scene, seg):
    return np.where(seg >= 0, scene.geom_obj[np.maximum(seg, 0)], 0)


@pytest.mark.parametrize("variant,randomised", [(0, False), (1, True), (2, True)])
def test_object_agreement_with_mujoco(variant, randomised):
    """render_ids vs MuJoCo's segmentation at 64x64: >= 90% of pixels overall, and each
    ring and instrument MuJoCo sees covers mostly the same pixels (IoU >= 0.5)."""
    scene = RD.render_scene()
    m = mujoco.MjModel.from_xml_path(S.asset_path("spartan"))
    frame = _frame(variant)
    params = (
        RD.sample_render_params(jax.random.PRNGKey(variant))
        if randomised
        else RD.nominal_render_params()
    )
    seg, _ = _mujoco_images(m, frame, params, 64, 64)
    ref = _classes(scene, seg)
    ids = np.asarray(RD.render_ids(frame, params, height=64, width=64, scene=scene))
    assert ids.shape == (64, 64)
    assert (ids == ref).mean() >= 0.9
    names = scene.object_names
    moving = [i for i, n in enumerate(names) if n.startswith(("ring", "instrument"))]
    seen = [i for i in moving if (ref == i).sum() >= 4]
    assert len(seen) >= 4  # the states put several moving objects in view
    for i in seen:
        iou = ((ref == i) & (ids == i)).sum() / ((ref == i) | (ids == i)).sum()
        assert iou >= 0.5, names[i]


def test_rgb_close_to_mujoco():
    """Nominal render vs MuJoCo's RGB (same light, headlight, colours; no specular in ours):
    mean absolute difference below 0.08 per channel."""
    scene = RD.render_scene()
    m = mujoco.MjModel.from_xml_path(S.asset_path("spartan"))
    frame, params = _frame(0), RD.nominal_render_params()
    _, rgb_ref = _mujoco_images(m, frame, params, 64, 64)
    img = np.asarray(RD.render(frame, params, height=64, width=64, scene=scene))
    assert np.abs(img - rgb_ref).mean() < 0.08


def test_new_static_geom_renders_without_code_changes():
    """A static box added to the MJCF (a SARAS-like coloured square) is read from the
    model, gets an object id, and matches MuJoCo's segmentation of it."""
    xml = S.build_xml("spartan").replace(
        "<worldbody>",
        '<worldbody>\n    <geom name="square" type="box" size="0.012 0.012 0.0003" pos="0.0 -0.045 0.0003" '
        'rgba="0.9 0.2 0.8 1" contype="0" conaffinity="0"/>',
    )
    m = mujoco.MjModel.from_xml_string(xml)
    scene = build_scene(m, "test_square")
    assert "square" in scene.object_names
    frame, params = _frame(0), RD.nominal_render_params(scene)
    seg, _ = _mujoco_images(m, frame, params, 64, 64)
    ref = _classes(scene, seg)
    ids = np.asarray(RD.render_ids(frame, params, height=64, width=64, scene=scene))
    sq = scene.object_names.index("square")
    assert (ref == sq).sum() > 10
    assert ((ref == sq) & (ids == sq)).sum() / ((ref == sq) | (ids == sq)).sum() >= 0.8
    assert (ids == ref).mean() >= 0.9


def test_unsupported_geom_type_is_refused():
    """The caster draws planes, spheres, capsules, cylinders and boxes; an ellipsoid is named."""
    xml = S.build_xml("spartan").replace(
        "<worldbody>", '<worldbody>\n    <geom name="blob" type="ellipsoid" size="0.01 0.02 0.01"/>'
    )
    with pytest.raises(ValueError, match="blob"):
        build_scene(mujoco.MjModel.from_xml_string(xml))


def test_jit_shapes_range_and_no_recompile():
    """(H, W, 3) float32 in [0, 1] for a non-square size; a second call with other
    values reuses the compiled function (traced once)."""
    traces = []

    def f(frame, params):
        traces.append(1)
        return RD.render(frame, params, 24, 40)

    fn = jax.jit(f)
    a = fn(_frame(0), RD.sample_render_params(jax.random.PRNGKey(0)))
    b = fn(_frame(1), RD.sample_render_params(jax.random.PRNGKey(1)))
    assert a.shape == b.shape == (24, 40, 3) and a.dtype == jnp.float32
    assert len(traces) == 1
    for x in (a, b):
        assert float(x.min()) >= 0.0 and float(x.max()) <= 1.0
    assert not np.allclose(a, b)


def test_vmap_over_frames_and_params_matches_single_calls():
    """vmap over frames (one shared params: background cast once) and over frames and
    params together equal per-item renders."""
    frames = jax.tree.map(lambda *x: jnp.stack(x), _frame(0), _frame(1))
    params = jax.vmap(RD.sample_render_params)(jax.random.split(jax.random.PRNGKey(3), 2))
    p0 = jax.tree.map(lambda x: x[0], params)
    one = lambda fr, p: RD.render(fr, p, 64, 64)
    by_frame = jax.jit(jax.vmap(one, in_axes=(0, None)))(frames, p0)
    by_both = jax.jit(jax.vmap(one))(frames, params)
    for i in range(2):
        fr = jax.tree.map(lambda x, i=i: x[i], frames)
        pi = jax.tree.map(lambda x, i=i: x[i], params)
        np.testing.assert_allclose(by_frame[i], RD.render(fr, p0, height=64, width=64), atol=2e-3)
        np.testing.assert_allclose(by_both[i], RD.render(fr, pi, height=64, width=64), atol=2e-3)


def test_randomisation_deterministic_and_within_ranges():
    """Same key -> identical params; cameras within the 20 degree cone about the nominal view
    direction (and reaching near it), distance within +-10% of the orbit, unit rotations."""
    a = RD.sample_render_params(jax.random.PRNGKey(7))
    b = RD.sample_render_params(jax.random.PRNGKey(7))
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    scene, nom = RD.render_scene(), RD.nominal_render_params()
    ps = jax.vmap(RD.sample_render_params)(jax.random.split(jax.random.PRNGKey(0), 2000))
    d0 = -np.asarray(nom.cam_mat[:, 2])
    d = -np.asarray(ps.cam_mat[:, :, 2])
    ang = np.degrees(np.arccos(np.clip(d @ d0, -1, 1)))
    assert ang.max() <= 20.0 + 1e-3 and ang.max() > 18.0
    pivot = np.asarray(nom.cam_pos) + scene.pivot_dist * d0
    dist = np.linalg.norm(np.asarray(ps.cam_pos) - pivot, axis=1) / scene.pivot_dist
    assert dist.min() >= 0.9 - 1e-4 and dist.max() <= 1.1 + 1e-4
    # The camera still looks at the orbit's pivot.
    np.testing.assert_allclose(
        np.asarray(ps.cam_pos) + scene.pivot_dist * dist[:, None] * d,
        np.tile(pivot, (2000, 1)),
        atol=1e-5,
    )
    rtr = np.einsum("nji,njk->nik", np.asarray(ps.cam_mat), np.asarray(ps.cam_mat))
    np.testing.assert_allclose(rtr, np.tile(np.eye(3), (2000, 1, 1)), atol=1e-5)


def test_randomised_image_differs_but_stays_in_range():
    """Different keys give different images; a fixed key gives the same image twice."""
    fn = lambda p: RD.render(_frame(0), p, height=64, width=64)
    nominal = fn(RD.nominal_render_params())
    imgs = [fn(RD.sample_render_params(jax.random.PRNGKey(k))) for k in (0, 1, 0)]
    np.testing.assert_array_equal(imgs[0], imgs[2])
    assert np.abs(imgs[0] - imgs[1]).mean() > 0.01
    assert np.abs(imgs[0] - nominal).mean() > 0.01
    for x in imgs:
        assert float(x.min()) >= 0.0 and float(x.max()) <= 1.0


def test_interpolate_frames_hand_worked():
    """Two 10 Hz ticks at 30 fps: 4 frames at weights 0, 1/3, 2/3, 1; quaternions unit."""
    f0, f1 = _frame(0), _frame(1)
    frames = jax.tree.map(lambda *x: np.stack(x), f0, f1)
    rp, rq, tip, grip = interpolate_frames(frames, 0.1, 30)
    assert rp.shape == (4, 4, 3) and rq.shape == (4, 4, 4) and tip.shape == (4, 2, 4)
    np.testing.assert_allclose(
        rp[1], (2 * np.asarray(f0.ring_pos) + np.asarray(f1.ring_pos)) / 3, atol=1e-6
    )
    np.testing.assert_allclose(
        grip[2], (np.asarray(f0.grip) + 2 * np.asarray(f1.grip)) / 3, atol=1e-6
    )
    np.testing.assert_allclose(rq[3], np.asarray(f1.ring_quat), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(rq, axis=-1), 1.0, atol=1e-6)


def test_render_video_mujoco_writes_interpolated_mp4(tmp_path):
    """A 3-tick trajectory at 30 fps gives 7 frames of the requested size."""
    import imageio.v2 as imageio

    frames = jax.tree.map(lambda *x: np.stack(x), _frame(0), _frame(1), _frame(2))
    path = str(tmp_path / "ep.mp4")
    n = render_video_mujoco(frames, path, width=96, height=64)
    assert n == 7
    video = imageio.mimread(path)
    assert len(video) == 7 and video[0].shape == (64, 96, 3)


def test_bench_render_runs():
    """The render figure of ``jspartan bench sim`` is a positive frame rate."""
    from jspartan.bench.sim import bench_render

    fps = bench_render(batch=2, height=16, width=16, reps=1)
    assert np.isfinite(fps) and fps > 0


def test_entry_points_are_compiled_not_eager():
    """``render``, ``render_ids``, ``background`` and the loop's ``render_frame`` are jitted
    (sizes and scene static): called eagerly, op-by-op dispatch took 40 s for one 64x64
    ``render_ids`` on CPU against 3.8 s compiled (docs/bench/render.md)."""
    from jspartan import loop as LP

    for fn in (RD.render, RD.render_ids, RD.background, LP.render_frame):
        assert callable(getattr(fn, "lower", None)), fn

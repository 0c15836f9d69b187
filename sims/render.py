"""Jittable RGB renderer of the peg-and-ring scene: an analytic ray caster in JAX.

``img = render(frame, params, height, width)`` draws one frame (a :class:`Frame`,
or anything with ``ring_pos`` (4, 3), ``ring_quat`` (4, 4), ``tip`` (2, 4),
``grip`` (2,), e.g. :class:`sims.rollout.Frame`) as an (H, W, 3) float32 image in [0, 1]. It is
pure and jitted (``height``, ``width`` and ``scene`` static; called eagerly it would
dispatch op by op, ~10x slower on CPU than compiling it); vmap it over frames, over
:class:`RenderParams`, or both, inside other jitted code too.

How (measured: docs/bench/render.md): the static geoms (table, board,
pegs, any other static geom of the model) are cast over every pixel into a
background of depth, shaded colour and object id, which depends only on the
camera and light; vmapped over frames with shared params it is computed once.
Each moving body's small geoms (ring segments, wrist, jaws) are then cast only
inside a fixed-size pixel window around the projection of the body's bounding
sphere and depth-composited; a caller whose camera is fixed over many frames
computes :func:`background` once and passes it to :func:`render` (the closed
loop does, per episode); the long instrument shafts are cast densely.
Shading is Lambert (one directional light plus a headlight) plus ambient.
Window sizes are static: they bound a body at camera depth >= ``min_depth``
of the scene (7 cm: the closest in-view workspace point under the default
randomisation; the nominal camera sees the board from 27 cm); a body
closer than that may be clipped at its window's edge.

Domain randomisation (:func:`sample_render_params`): camera orbiting the
view target within a cone around the nominal view direction, distance and
roll changes; light direction and intensities; brightness, contrast,
saturation and hue jitter; Gaussian pixel noise.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from flax import struct

from sims import _raycast as RC
from sims import rotations as R
from sims._render_scene import RenderScene, body_poses, render_scene

__all__ = [
    "Frame",
    "RenderParams",
    "default_render_config",
    "nominal_render_params",
    "sample_render_params",
    "background",
    "layers",
    "render",
    "render_ids",
    "object_names",
    "render_scene",
]


@struct.dataclass
class Frame:
    """The state fields the renderer reads (leading axes allowed for vmap).

    Fields: ring_pos (4, 3), ring_quat (4, 4) (w, x, y, z), tip (2, 4) (x, y, z,
    roll), grip (2,) opening in [0, 1].
    """

    ring_pos: jax.Array
    ring_quat: jax.Array
    tip: jax.Array
    grip: jax.Array


@struct.dataclass
class RenderParams:
    """Per-image rendering parameters (all traced: vmap over them freely).

    Fields:
      cam_pos: (3,) camera position. cam_mat: (3, 3) camera axes as columns
        (MuJoCo convention: x right, y up, looking along -z).
      light_dir: (3,) unit direction the light travels. light: () its diffuse
        intensity. headlight: () diffuse intensity of a light along the view.
        ambient: ().
      brightness, contrast, saturation: () multiplicative factors (1 = none).
      hue: () hue rotation in radians (0 = none).
      noise_std: () standard deviation of Gaussian pixel noise.
      noise_key: PRNG key of the noise.
    """

    cam_pos: jax.Array
    cam_mat: jax.Array
    light_dir: jax.Array
    light: jax.Array
    headlight: jax.Array
    ambient: jax.Array
    brightness: jax.Array
    contrast: jax.Array
    saturation: jax.Array
    hue: jax.Array
    noise_std: jax.Array
    noise_key: jax.Array


def default_render_config() -> ml_collections.ConfigDict:
    """Ranges of the domain randomisation (``sample_render_params``)."""
    c = ml_collections.ConfigDict()
    c.cone_deg = 20.0  # camera view direction within this cone of the nominal one
    c.dist_scale = 0.1  # camera distance to the target times U(1 - s, 1 + s)
    c.roll_deg = 10.0  # camera roll about its view axis, U(-r, r)
    c.light_cone_deg = 35.0
    c.light = (0.5, 1.0)
    c.headlight = (0.2, 0.5)
    c.ambient = (0.05, 0.25)
    c.brightness = 0.2  # factor U(1 - b, 1 + b); contrast and saturation alike
    c.contrast = 0.2
    c.saturation = 0.3
    c.hue = 0.15  # rotation U(-h, h) radians
    c.noise_std = (0.0, 0.03)
    return c


def _scene(scene):
    return render_scene("spartan") if scene is None else scene


def nominal_render_params(scene: RenderScene | None = None) -> RenderParams:
    """The model's camera and lights, no colour jitter, no noise."""
    s = _scene(scene)
    f = lambda v: jnp.asarray(v, jnp.float32)
    return RenderParams(
        cam_pos=f(s.cam_pos),
        cam_mat=f(s.cam_mat),
        light_dir=f(s.light_dir),
        light=f(s.light_diffuse),
        headlight=f(s.headlight),
        ambient=f(s.ambient),
        brightness=f(1.0),
        contrast=f(1.0),
        saturation=f(1.0),
        hue=f(0.0),
        noise_std=f(0.0),
        noise_key=jax.random.PRNGKey(0),
    )


def _cone(key, axis, e1, e2, max_deg):
    """A unit vector uniform on the spherical cap of half-angle max_deg about axis."""
    kc, kp = jax.random.split(key)
    cos_t = jax.random.uniform(kc, minval=jnp.cos(jnp.deg2rad(max_deg)), maxval=1.0)
    sin_t = jnp.sqrt(jnp.maximum(1.0 - cos_t**2, 0.0))
    phi = jax.random.uniform(kp, maxval=2 * jnp.pi)
    perp = jnp.cos(phi) * e1 + jnp.sin(phi) * e2
    return cos_t * axis + sin_t * perp, jnp.arctan2(sin_t, cos_t), jnp.cross(axis, perp)


def sample_render_params(
    key, cfg: ml_collections.ConfigDict | None = None, scene=None
) -> RenderParams:
    """Randomised :class:`RenderParams` from ``key`` within ``cfg``'s ranges (jittable)."""
    cfg = default_render_config() if cfg is None else cfg
    s = _scene(scene)
    nom = nominal_render_params(s)
    ks = dict(
        zip("cam dist roll light li hl amb br co sa hu ns noise".split(), jax.random.split(key, 13))
    )
    u = lambda k, lo, hi: jax.random.uniform(ks[k], minval=lo, maxval=hi)
    # Camera: orbit the target so the view direction stays within the cone.
    m0 = nom.cam_mat
    d0 = -m0[:, 2]
    pivot = nom.cam_pos + s.pivot_dist * d0
    d, theta, axis = _cone(ks["cam"], d0, m0[:, 0], m0[:, 1], cfg.cone_deg)
    rot = R.to_matrix(R.axis_angle(axis / jnp.linalg.norm(axis), theta))
    roll = jnp.deg2rad(u("roll", -cfg.roll_deg, cfg.roll_deg))
    rot = R.to_matrix(R.axis_angle(d, roll)) @ rot
    dist = s.pivot_dist * u("dist", 1 - cfg.dist_scale, 1 + cfg.dist_scale)
    # Light: a cone about the nominal direction.
    l0 = nom.light_dir
    a = jnp.where(jnp.abs(l0[0]) < 0.9, jnp.array([1.0, 0, 0]), jnp.array([0, 1.0, 0]))
    e1 = jnp.cross(l0, a)
    e1 = e1 / jnp.linalg.norm(e1)
    light_dir, _, _ = _cone(ks["light"], l0, e1, jnp.cross(l0, e1), cfg.light_cone_deg)
    sym = lambda k, w: u(k, 1.0 - w, 1.0 + w)
    return RenderParams(
        cam_pos=pivot - dist * d,
        cam_mat=rot @ m0,
        light_dir=light_dir,
        light=u("li", *cfg.light),
        headlight=u("hl", *cfg.headlight),
        ambient=u("amb", *cfg.ambient),
        brightness=sym("br", cfg.brightness),
        contrast=sym("co", cfg.contrast),
        saturation=sym("sa", cfg.saturation),
        hue=u("hu", -cfg.hue, cfg.hue),
        noise_std=u("ns", *cfg.noise_std),
        noise_key=ks["noise"],
    )


# ----------------------------------------------------------------------- casting
def _focal(height: int, fovy: float) -> float:
    return 0.5 * height / np.tan(np.deg2rad(fovy) / 2)


def _rays(params, rows, cols, f, height, width):
    """Unit world directions (3 arrays of len(rows) * len(cols)) through pixel centres."""
    x = (cols.astype(jnp.float32) + 0.5 - width / 2) / f
    y = -(rows.astype(jnp.float32) + 0.5 - height / 2) / f
    x, y = (v.reshape(-1) for v in jnp.broadcast_arrays(x[None, :], y[:, None]))
    m = params.cam_mat
    d = tuple(m[i, 0] * x + m[i, 1] * y - m[i, 2] for i in range(3))
    inv = 1.0 / jnp.sqrt(RC.dot(d, d))
    return tuple(v * inv for v in d)


def _shade(albedo, n, d, params):
    """Lambert shading of albedo (N, 3) with normals n and view rays d (3 arrays (N,))."""
    nd = RC.dot(n, d)
    s = jnp.where(nd > 0, -1.0, 1.0)  # face the camera
    lam = (
        params.ambient
        + params.light * jnp.maximum(-s * RC.dot(n, tuple(params.light_dir)), 0.0)
        + params.headlight * jnp.maximum(-s * nd, 0.0)
    )
    return albedo * lam[:, None]


def _cast(groups, pos, mat, size, rgb, obj, o, d, params):
    """Nearest hit of rays d (3 arrays (N,)) among K prims sorted into type ``groups``.

    Returns depth (N,) (inf: miss), shaded colour (N, 3), object id (N,) (0: miss).
    """
    o = tuple(o)
    tt = jnp.concatenate(
        [RC.intersect(g, o, d, pos[a:b], mat[a:b], size[a:b]) for g, a, b in groups]
    )
    if tt.shape[0] == 1:
        # One primitive: broadcast instead of gathering at a constant k = 0. (XLA
        # constant-folds a gather of constant tables at constant indices into a
        # (batch x pixels x 3) constant: seconds of compile and a huge executable.)
        k, t = None, tt[0]
        pick = lambda a: jnp.broadcast_to(jnp.asarray(a)[0], t.shape + jnp.shape(a)[1:])
    else:
        k, t = jnp.argmin(tt, 0), jnp.min(tt, 0)
        pick = lambda a: jnp.asarray(a)[k]
    hit = jnp.isfinite(t)
    tz = jnp.where(hit, t, 0.0)
    p = tuple(oi + tz * di for oi, di in zip(o, d))
    pk, mk, sk = pick(pos), pick(mat), pick(size)
    n = RC.normal(groups[0][0], p, pk, mk, sk)
    for g, a, b in groups[1:]:
        sel = (k >= a) & (k < b)
        n = tuple(jnp.where(sel, x, y) for x, y in zip(RC.normal(g, p, pk, mk, sk), n))
    col = _shade(pick(rgb), n, d, params)
    return t, jnp.where(hit[:, None], col, 0.0), jnp.where(hit, pick(obj), 0)


def _cast_prims(prims, pos, mat, o, d, params):
    return _cast(
        prims.groups, pos, mat, jnp.asarray(prims.size), prims.rgb, prims.obj, o, d, params
    )


def _composite(layer, t, col, obj):
    depth, rgb, ids = layer
    near = t < depth
    return (
        jnp.where(near, t, depth),
        jnp.where(near[..., None], col, rgb),
        jnp.where(near, obj, ids),
    )


def _posed(local_pos, local_mat, bpos, bmat):
    """World pos (K, 3) and mat (K, 3, 3) of body-frame prims given their bodies' poses."""
    pos = bpos + jnp.einsum("kij,kj->ki", bmat, jnp.asarray(local_pos))
    return pos, jnp.einsum("kij,kjl->kil", bmat, jnp.asarray(local_mat))


def _window_shape(radius, height, width, f, min_depth):
    beta = np.arcsin(min(radius / min_depth, 0.99))

    def span(half_px, n):
        a = min(np.arctan(half_px / f), np.pi / 2 - beta - 0.05)
        return int(min(np.ceil(f * (np.tan(a + beta) - np.tan(a - beta))) + 2, n))

    return span(height / 2, height), span(width / 2, width)


def _window_origin(params, centre, radius, f, height, width, shape):
    """Top-left pixel of a window of ``shape`` holding the projection of a sphere."""
    v = params.cam_mat.T @ (centre - params.cam_pos)
    x, y, z = v[0], v[1], -v[2]

    def rng(a_num, n, size, sign):
        rho = jnp.sqrt(a_num**2 + z**2)
        beta = jnp.arcsin(jnp.clip(radius / jnp.maximum(rho, 1e-9), 0.0, 0.99))
        alpha = jnp.arctan2(a_num, z)
        lo = jnp.tan(jnp.clip(alpha - beta, -1.5, 1.5))
        hi = jnp.tan(jnp.clip(alpha + beta, -1.5, 1.5))
        mid = n / 2 + sign * f * 0.5 * (lo + hi)
        return jnp.clip(jnp.round(mid - size / 2), 0, n - size).astype(jnp.int32)

    return rng(y, height, shape[0], -1.0), rng(x, width, shape[1], 1.0)


@functools.partial(jax.jit, static_argnames=("height", "width", "scene"))
def background(params: RenderParams, height: int, width: int, scene: RenderScene):
    """The static geoms over every pixel: depth (H, W), colour (H, W, 3), ids (H, W)."""
    f = _focal(height, scene.cam_fovy)
    d = _rays(params, jnp.arange(height), jnp.arange(width), f, height, width)
    st = scene.static
    t, col, obj = _cast_prims(
        st, jnp.asarray(st.pos), jnp.asarray(st.mat), params.cam_pos, d, params
    )
    return t, col, obj  # flat (H * W, ...)


def _window_hits(win, bpos, bmat, params, f, height, width, min_depth):
    """Casts one group of body windows: flat pixel index, depth, colour, id (G * S,)."""
    shape = _window_shape(win.radius, height, width, f, min_depth)

    def one(body, lpos, lmat, size, rgb, obj, centre):
        p, m = bpos[body], bmat[body]
        r0, c0 = _window_origin(params, p + m @ centre, win.radius, f, height, width, shape)
        rows, cols = r0 + jnp.arange(shape[0]), c0 + jnp.arange(shape[1])
        d = _rays(params, rows, cols, f, height, width)
        k = lpos.shape[0]
        pos, mat = _posed(lpos, lmat, jnp.broadcast_to(p, (k, 3)), jnp.broadcast_to(m, (k, 3, 3)))
        t, col, oid = _cast(win.groups, pos, mat, size, rgb, obj, params.cam_pos, d, params)
        return (rows[:, None] * width + cols[None, :]).reshape(-1), t, col, oid

    out = jax.vmap(one)(
        *(
            jnp.asarray(x)
            for x in (win.body, win.pos, win.mat, win.size, win.rgb, win.obj, win.centre)
        )
    )
    return tuple(x.reshape((-1,) + x.shape[2:]) for x in out)


def _as_frame(frame):
    """Accepts any object with the four fields, or a mapping of them."""
    if isinstance(frame, dict):
        return Frame(frame["ring_pos"], frame["ring_quat"], frame["tip"], frame["grip"])
    return frame


def layers(frame, params: RenderParams, height: int, width: int, scene: RenderScene, bg=None):
    """Composited depth (H * W,), linear colour (H * W, 3) and object ids (H * W,) of a frame.

    ``bg``: :func:`background` of the same params, size and scene, when precomputed
    (it depends only on the camera and light); cast here when None.
    """
    frame = _as_frame(frame)
    f = _focal(height, scene.cam_fovy)
    layer = background(params, height, width, scene) if bg is None else bg
    bpos, bquat = body_poses(scene, frame.ring_pos, frame.ring_quat, frame.tip, frame.grip)
    bmat = R.to_matrix(bquat)
    if scene.dense.n:
        d = _rays(params, jnp.arange(height), jnp.arange(width), f, height, width)
        b = scene.dense.body
        pos, mat = _posed(scene.dense.pos, scene.dense.mat, bpos[b], bmat[b])
        layer = _composite(layer, *_cast_prims(scene.dense, pos, mat, params.cam_pos, d, params))
    if scene.windows:
        hits = [
            _window_hits(w, bpos, bmat, params, f, height, width, scene.min_depth)
            for w in scene.windows
        ]
        idx, t, col, obj = (jnp.concatenate(x) for x in zip(*hits))
        n = height * width
        # One scatter-min for the nearest window hit per pixel, one scatter of its colour and id.
        tmin = jnp.full(n, jnp.inf).at[idx].min(t)
        wins = jnp.isfinite(t) & (t <= tmin[idx])
        payload = jnp.concatenate([col, obj[:, None].astype(col.dtype)], 1)
        pay = jnp.zeros((n, 4), col.dtype).at[jnp.where(wins, idx, n)].set(payload, mode="drop")
        layer = _composite(layer, tmin, pay[:, :3], pay[:, 3].astype(jnp.int32))
    return layer


def _jitter(img, params):
    """Brightness, contrast, saturation and hue (a rotation of the YIQ chroma plane)."""
    lum_w = jnp.array([0.299, 0.587, 0.114], jnp.float32)
    img = img * params.brightness
    mean = jnp.mean(img @ lum_w)
    img = (img - mean) * params.contrast + mean
    lum = (img @ lum_w)[..., None]
    img = lum + params.saturation * (img - lum)
    yiq = jnp.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
    c, s = jnp.cos(params.hue), jnp.sin(params.hue)
    rot = jnp.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    m = jnp.linalg.inv(yiq) @ rot @ yiq
    return img @ m.T


@functools.partial(jax.jit, static_argnames=("height", "width", "scene"))
def render(
    frame,
    params: RenderParams,
    height: int = 128,
    width: int = 128,
    *,
    key=None,
    scene: RenderScene | None = None,
    bg=None,
) -> jax.Array:
    """RGB image of one frame.

    Args:
      frame: ring_pos (4, 3), ring_quat (4, 4) (w, x, y, z), tip (2, 4), grip (2,).
      params: :class:`RenderParams` (camera, light, colour jitter, noise).
      height, width: image size in pixels (static).
      key: PRNG key of the pixel noise; ``params.noise_key`` when None (pass a
        per-frame key when one params is shared by many frames).
      scene: :func:`render_scene` of the task (static); the SPARTAN board when None.
      bg: the precomputed :func:`background` of ``params`` (a camera fixed over many
        frames); cast here when None.
    Returns:
      (height, width, 3) float32 in [0, 1].
    """
    scene = _scene(scene)
    _, rgb, _ = layers(frame, params, height, width, scene, bg)
    img = _jitter(rgb.reshape(height, width, 3), params)
    key = params.noise_key if key is None else key
    img = img + params.noise_std * jax.random.normal(key, img.shape, img.dtype)
    return jnp.clip(img, 0.0, 1.0).astype(jnp.float32)


@functools.partial(jax.jit, static_argnames=("height", "width", "scene"))
def render_ids(
    frame,
    params: RenderParams,
    height: int = 128,
    width: int = 128,
    *,
    scene: RenderScene | None = None,
) -> jax.Array:
    """Per-pixel object ids (height, width) int32; names in :func:`object_names`."""
    scene = _scene(scene)
    return layers(frame, params, height, width, scene)[2].reshape(height, width).astype(jnp.int32)


def object_names(scene: RenderScene | None = None) -> tuple:
    """Names of the object ids of :func:`render_ids` (0 = ``none``: nothing hit)."""
    return _scene(scene).object_names

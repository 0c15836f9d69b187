"""What the ray caster draws, read once from the MjModel (numpy constants).

Static geoms (on bodies welded to the world) are kept in the world frame and
drawn into a per-camera background; geoms of moving bodies (ring free bodies,
instrument mocap bodies) are kept in their body frame. A moving geom small
enough to bound (a ring segment, a jaw) is cast only inside a pixel window
around its body's projection; a long one (an instrument shaft) over the whole
image. New static geoms (a SARAS board's coloured squares) need no code: any
visible plane, sphere, capsule, cylinder or box is read from the model.

Object ids (per pixel, :func:`sims.render.render_ids`): 0 = nothing, then one
id per visible static geom in model order (named by the geom), then one per
ring body, then one per instrument (tip body + its jaw bodies).
"""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp
import mujoco
import numpy as np

from sims import _raycast as RC
from sims import layout as L
from sims import scene as scene_lib
from sims.tool_geometry import tool_poses

# Moving geoms whose bounding sphere is wider than this are cast densely.
DENSE_RADIUS = 0.03
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)


@dataclasses.dataclass(frozen=True, eq=False)
class Prims:
    """Primitives sorted by type; ``groups`` = ((type, start, stop), ...)."""

    pos: np.ndarray  # (K, 3)
    mat: np.ndarray  # (K, 3, 3) columns = local axes
    size: np.ndarray  # (K, 3)
    rgb: np.ndarray  # (K, 3)
    obj: np.ndarray  # (K,) int32 object id
    body: np.ndarray  # (K,) int32 moving-body index (-1 for static)
    groups: tuple

    @property
    def n(self) -> int:
        return len(self.obj)


@dataclasses.dataclass(frozen=True, eq=False)
class Windows:
    """G moving bodies with the same small-geom layout, cast in equal pixel windows.

    Arrays have a leading G axis; ``pos``/``mat`` and ``centre`` (the bounding
    sphere's centre) are in each body's frame; ``radius`` bounds them all.
    """

    body: np.ndarray  # (G,) moving-body index
    pos: np.ndarray  # (G, K, 3)
    mat: np.ndarray  # (G, K, 3, 3)
    size: np.ndarray  # (G, K, 3)
    rgb: np.ndarray  # (G, K, 3)
    obj: np.ndarray  # (G, K)
    groups: tuple
    centre: np.ndarray  # (G, 3)
    radius: float


@dataclasses.dataclass(frozen=True, eq=False)
class RenderScene:
    """Static description of a task's scene for the renderer (hashable by identity)."""

    task: str
    static: Prims
    dense: Prims  # moving geoms cast over the whole image (body frame)
    windows: tuple  # of Windows
    bodies: tuple  # per moving body: ("ring", i) | ("tip", arm) | ("jaw", arm, j)
    object_names: tuple
    geom_obj: np.ndarray  # (ngeom,) object id of each MuJoCo geom (-1: not drawn)
    cam_pos: np.ndarray  # (3,) nominal camera
    cam_mat: np.ndarray  # (3, 3) columns x, y, z (camera looks along -z)
    cam_fovy: float  # degrees
    pivot_dist: float  # camera to the point it orbits under randomisation
    light_dir: np.ndarray  # (3,) direction the light travels
    light_diffuse: float
    ambient: float
    headlight: float
    min_depth: float  # closest camera depth of a moving body (window sizes)


def _support(gtype: int, pos, mat, size):
    """Points (P, 3) and a radius whose balls cover the geom (body frame)."""
    if gtype == RC.SPHERE:
        return pos[None], float(size[0])
    if gtype in (RC.CAPSULE, RC.CYLINDER):
        return pos + np.outer([-1.0, 1.0], size[1] * mat[:, 2]), float(size[0])
    if gtype == RC.BOX:
        corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T * size
        return pos + corners @ mat.T, 0.0
    return pos[None], np.inf


def _moving_body(name: str):
    if name.startswith("ring") and name[4:].isdigit():
        return ("ring", int(name[4:]))
    if name.startswith("tip_") and name[4:] in ("L", "R"):
        return ("tip", "LR".index(name[4:]))
    if name.startswith("jaw_") and name[4:5] in ("L", "R") and name[5:].isdigit():
        return ("jaw", "LR".index(name[4]), int(name[5:]))
    raise ValueError(f"the renderer does not know how to pose moving body '{name}'")


def _object_name(src) -> str:
    return f"ring{src[1]}" if src[0] == "ring" else "instrument_" + "LR"[src[1]]


def _prims(rows) -> Prims:
    rows = sorted(rows, key=lambda r: r["type"])
    groups, start = [], 0
    for t in sorted({r["type"] for r in rows}):
        k = sum(r["type"] == t for r in rows)
        groups.append((t, start, start + k))
        start += k

    def col(key, shape, dtype=np.float32):
        return np.array([r[key] for r in rows], dtype).reshape((len(rows),) + shape)

    return Prims(
        pos=col("pos", (3,)),
        mat=col("mat", (3, 3)),
        size=col("size", (3,)),
        rgb=col("rgb", (3,)),
        obj=col("obj", (), np.int32),
        body=col("body", (), np.int32),
        groups=tuple(groups),
    )


def _rgba(m: mujoco.MjModel, g: int) -> np.ndarray:
    mat = m.geom_matid[g]
    rgba = m.geom_rgba[g].astype(np.float32)
    if mat >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        rgba = m.mat_rgba[mat].astype(np.float32)
    return rgba


def build_scene(m: mujoco.MjModel, task: str = "spartan", min_depth: float = 0.07) -> RenderScene:
    """Reads the drawable geoms, camera and light of ``m`` (see module docstring)."""
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    names, geom_obj = ["none"], -np.ones(m.ngeom, np.int32)
    static_rows, moving_rows, bodies, body_obj = [], [], [], {}
    for g in range(m.ngeom):
        rgba = _rgba(m, g)
        if rgba[3] <= 0 or m.geom_group[g] >= 3:
            continue  # invisible (ring collision proxies)
        gtype = int(m.geom_type[g])
        if gtype not in RC.SUPPORTED:
            raise ValueError(
                f"geom '{m.geom(g).name}' has type {gtype}: the ray caster draws "
                "only planes, spheres, capsules, cylinders and boxes"
            )
        b = int(m.geom_bodyid[g])
        row = dict(type=gtype, size=m.geom_size[g], rgb=rgba[:3])
        if m.body_weldid[b] == 0 and m.body_mocapid[b] < 0:
            names.append(m.geom(g).name or f"geom{g}")
            row.update(
                pos=d.geom_xpos[g], mat=d.geom_xmat[g].reshape(3, 3), obj=len(names) - 1, body=-1
            )
            static_rows.append(row)
        else:
            src = _moving_body(m.body(b).name)
            if src not in bodies:
                bodies.append(src)
            oname = _object_name(src)
            if oname not in body_obj:
                names.append(oname)
                body_obj[oname] = len(names) - 1
            gm = np.zeros(9)
            mujoco.mju_quat2Mat(gm, m.geom_quat[g])
            row.update(
                pos=m.geom_pos[g], mat=gm.reshape(3, 3), obj=body_obj[oname], body=bodies.index(src)
            )
            row["support"] = _support(gtype, row["pos"], row["mat"], m.geom_size[g])
            pts, rad = row["support"]
            row["bound"] = float(np.linalg.norm(pts - row["pos"], axis=1).max() + rad)
            moving_rows.append(row)
        geom_obj[g] = row["obj"]
    dense = [r for r in moving_rows if r["bound"] > DENSE_RADIUS]
    per_body = {}  # (type groups, radius) -> [(body, Prims, centre)]
    for bi in range(len(bodies)):
        rows = [r for r in moving_rows if r["body"] == bi and r["bound"] <= DENSE_RADIUS]
        if not rows:
            continue
        pts = np.concatenate([r["support"][0] for r in rows])
        rad = np.concatenate([np.full(len(r["support"][0]), r["support"][1]) for r in rows])
        centre = 0.5 * ((pts - rad[:, None]).min(0) + (pts + rad[:, None]).max(0))
        radius = round(float(np.max(np.linalg.norm(pts - centre, axis=1) + rad)), 6)
        prims = _prims(rows)
        per_body.setdefault((prims.groups, radius), []).append((bi, prims, centre))
    # Bodies of the same layout (the four rings, the four jaws) are cast together.
    windows = tuple(
        Windows(
            body=np.array([b for b, _, _ in v], np.int32),
            pos=np.stack([p.pos for _, p, _ in v]),
            mat=np.stack([p.mat for _, p, _ in v]),
            size=np.stack([p.size for _, p, _ in v]),
            rgb=np.stack([p.rgb for _, p, _ in v]),
            obj=np.stack([p.obj for _, p, _ in v]),
            groups=groups,
            centre=np.stack([c for _, _, c in v]).astype(np.float32),
            radius=radius + 1e-6,
        )
        for (groups, radius), v in per_body.items()
    )
    cam = m.camera("endoscope").id
    cam_mat = d.cam_xmat[cam].reshape(3, 3).astype(np.float32)

    view = -cam_mat[:, 2]
    pivot = float(np.dot(L.CAMERA_TARGET - d.cam_xpos[cam], view))
    light = m.light_dir[0] / np.linalg.norm(m.light_dir[0]) if m.nlight else np.array([0, 0, -1.0])
    return RenderScene(
        task=task,
        static=_prims(static_rows),
        dense=_prims(dense),
        windows=windows,
        bodies=tuple(bodies),
        object_names=tuple(names),
        geom_obj=geom_obj,
        cam_pos=d.cam_xpos[cam].astype(np.float32),
        cam_mat=cam_mat,
        cam_fovy=float(m.cam_fovy[cam]),
        pivot_dist=pivot,
        light_dir=light.astype(np.float32),
        light_diffuse=float(m.light_diffuse[0].mean()) if m.nlight else 0.8,
        ambient=float(
            m.vis.headlight.ambient.mean() + (m.light_ambient[0].mean() if m.nlight else 0)
        ),
        headlight=float(m.vis.headlight.diffuse.mean()) if m.vis.headlight.active else 0.0,
        min_depth=min_depth,
    )


@functools.cache
def render_scene(task: str = "spartan") -> RenderScene:
    """The cached :class:`RenderScene` of ``task`` (from :func:`sims.scene.load_model`)."""
    return build_scene(scene_lib.load_model(task), task)


def body_poses(scene: RenderScene, ring_pos, ring_quat, tip, grip):
    """World poses of the moving bodies: (B, 3) positions and (B, 4) quaternions."""
    tip_q, jaw_q = tool_poses(tip, grip)
    pos, quat = [], []
    for src in scene.bodies:
        if src[0] == "ring":
            pos.append(ring_pos[src[1]])
            quat.append(ring_quat[src[1]])
        elif src[0] == "tip":
            pos.append(tip[src[1], :3])
            quat.append(tip_q[src[1]])
        else:
            pos.append(tip[src[1], :3])
            quat.append(jaw_q[src[1], src[2]])
    return jnp.stack(pos), jnp.stack(quat)

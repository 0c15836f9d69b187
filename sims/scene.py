"""The peg-and-ring MJCF scene, built from :mod:`sims.layout`.

The committed ``sims/assets/spartan.xml`` is the output of :func:`build_xml`
(``python -m sims.scene`` rewrites it; a test checks they agree), so the XML a
user opens in MuJoCo's viewer is exactly the model the code steps.

Modelling choices (measured: docs/bench/sim.md, "The scene"):
- pegs and ring segments are capsules (cylinders take MJX's slow SDF path);
- ring segments collide with pegs through contype/conaffinity bits; a ring meets the
  table through one invisible sphere (the tube's radius) at each polygon vertex. A
  capsule's lowest point over a plane is always one of its end spheres, so these 8
  sphere-plane contacts are the segment-plane contact geometry exactly, without the 16
  (each vertex twice) that 8 capsule-plane pairs give: 32 fewer contacts, 128 fewer
  constraint rows of 408, per step. (Two coincident rows act as one row with half the
  regulariser, a stiffer contact; matching it with one row of impedance 2d / (1 + d) made
  float32 MJX drift millimetres from MuJoCo C on the table, so the default impedance stays);
  rings collide with each other only through two crossed "proxy" capsules
  spanning each ring (explicit frictionless, softened ``<pair>`` list: 24 pairs),
  enough to stack rings on a peg at a fraction of the cost of all 384
  segment-segment pairs. The pairs use condim 1 so that MJX puts them in a
  collision group of their own: with the ring-peg condim-3 capsule pairs they
  were culled by ``max_geom_pairs`` and stacks sank. (Box proxies gave NaN in
  MJX's box-box with parallel edges; centre spheres miss when rings sit
  off-centre around a peg.);
- ``max_geom_pairs`` = 32 (>= 8 segments x 4 rings; fewer drops needed
  ring-peg contacts);
- instruments are mocap bodies (shaft + two jaws) without collision: a grasp is
  a kinematic attachment handled in :mod:`sims.env`, so the tools never push
  rings through pegs and cost no degrees of freedom.
"""

from __future__ import annotations

import functools
import itertools
import os

import mujoco
import numpy as np

from sims import layout as L
from sims import saras_layout

ASSET_DIR = os.path.join(os.path.dirname(__file__), "assets")
TIMESTEP = 0.002
# The solver's caps. Newton 4: with 3 a ring dropped onto another was thrown off the peg
# (test_chaotic_drops_reach_the_same_end_state). Line search 4, not 8: over 4 default
# rollouts (1,200 s simulated, ~85k Newton iterations, MJX) 64% of line searches ended at
# their initial bracket, 93% within 4 steps and 5.7% ran into the cap of 8 without
# converging, so a cap of 4 cuts ~1% more short; MJX against MuJoCo C and the stacking
# tests are unchanged, and with the masked solver on a GPU every step pays the cap
# (1.28x at 46 scenes on an H100, docs/bench/sim.md).
ITERATIONS, LS_ITERATIONS = 4, 4
# Ring-ring pairs: damping ratio 1.5. A ring released over a peg meets a ring resting round
# it at ~0.8 m/s, 1.6 mm per step against 3 mm of two tubes. Critically damped (the default)
# it sank through the lower ring, which was thrown ~1 cm up, and the two swapped (MuJoCo C
# and MJX alike). MuJoCo keeps the damping (2 / timeconst) and lowers the stiffness by the
# ratio squared: at 1.5 the ring stops on top and a stack sags 0.1 mm; at 3 it sagged 1.4 mm.
RING_RING_SOLREF = "0.004 1.5"

# Collision bits: pegs 1 <-> ring segments 2; table 4 <-> ring vertex spheres 8; ring
# proxies use explicit pairs.
_STATIC = 'contype="1" conaffinity="2"'
_TABLE = 'contype="4" conaffinity="8"'
_SEGMENT = 'contype="2" conaffinity="1"'
_VERTEX = 'contype="8" conaffinity="4"'
_NOCOLL = 'contype="0" conaffinity="0"'


def _rgba(c) -> str:
    return " ".join(f"{v:g}" for v in L.COLOUR_RGBA[c] if True)


def _xyaxes(pos, target) -> str:
    f = np.asarray(target, np.float64) - pos
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return " ".join(f"{v:.6f}" for v in (*x, *y))


def _ring_body(i: int, colour: str) -> str:
    n, r, t = L.RING_SEGMENTS, L.RING_RADIUS, L.RING_TUBE
    # Segment endpoints on a polygon whose edge midpoints sit at radius r.
    rv = r / np.cos(np.pi / n)
    pts = [
        (rv * np.cos(2 * np.pi * (k + 0.5) / n), rv * np.sin(2 * np.pi * (k + 0.5) / n))
        for k in range(n)
    ]
    segs = []
    for k in range(n):
        (x0, y0), (x1, y1) = pts[k], pts[(k + 1) % n]
        segs.append(
            f'      <geom name="ring{i}_s{k}" type="capsule" size="{t}" '
            f'fromto="{x0:.6f} {y0:.6f} 0 {x1:.6f} {y1:.6f} 0" {_SEGMENT} '
            f'mass="{L.RING_MASS / n:.6g}" material="ring_{colour}"/>'
        )
    # Table contacts: one sphere per polygon vertex (see module doc).
    verts = [
        f'      <geom name="ring{i}_v{k}" type="sphere" size="{t}" pos="{x:.6f} {y:.6f} 0" '
        f'{_VERTEX} mass="1e-6" rgba="0 0 0 0" group="3"/>'
        for k, (x, y) in enumerate(pts)
    ]
    # Ring-ring contact proxies: two crossed capsules spanning the ring (see module doc).
    proxies = [
        f'      <geom name="ring{i}_p{a}" type="capsule" size="{t}" fromto="{-r * np.cos(a * np.pi / 2):.6f} '
        f'{-r * np.sin(a * np.pi / 2):.6f} 0 {r * np.cos(a * np.pi / 2):.6f} {r * np.sin(a * np.pi / 2):.6f} 0" '
        f'{_NOCOLL} mass="1e-6" rgba="0 0 0 0" group="3"/>'
        for a in (0, 1)
    ]
    x, y = L.OUTSIDE_SLOTS[i]
    return "\n".join(
        [
            f'    <body name="ring{i}" pos="{x:.4f} {y:.4f} {t:.4f}">',
            # Damping 1e-6: spin decays in ~0.1 s (I ~ m r^2), falls are untouched (m / c ~ 2000 s).
            f'      <joint name="ring{i}" type="free" damping="1e-6"/>',
            *segs,
            *verts,
            *proxies,
            "    </body>",
        ]
    )


def _tool_bodies(side: str, k: int) -> str:
    x, y, z = L.TIP_HOME[k]
    return "\n".join(
        [
            f'    <body name="tip_{side}" mocap="true" pos="{x:.4f} {y:.4f} {z:.4f}">',
            f'      <geom name="shaft_{side}" type="capsule" size="{L.SHAFT_RADIUS}" '
            f'fromto="0 0 0.004 0 0 {L.SHAFT_LENGTH}" {_NOCOLL} material="metal"/>',
            f'      <geom name="wrist_{side}" type="sphere" size="{L.SHAFT_RADIUS * 0.9:.4f}" '
            f'pos="0 0 0.002" {_NOCOLL} material="metal"/>',
            "    </body>",
            *[
                f'    <body name="jaw_{side}{j}" mocap="true" pos="{x:.4f} {y:.4f} {z:.4f}">\n'
                f'      <geom name="jaw_{side}{j}" type="capsule" size="{L.JAW_RADIUS}" '
                f'fromto="0 0 0 0 0 {-L.JAW_LENGTH}" {_NOCOLL} material="jaw"/>\n'
                "    </body>"
                for j in (0, 1)
            ],
        ]
    )


def build_xml(task: str = "spartan", max_geom_pairs: int = 32) -> str:
    """Returns the MJCF text of the scene of ``task`` (``spartan`` or ``saras``)."""
    if task not in ("spartan", "saras"):
        raise ValueError(f"unknown task '{task}': use 'spartan' or 'saras'")
    bx, by = L.BOARD_HALF
    pegs = "\n".join(
        f'    <geom name="peg{j}" type="capsule" size="{L.PEG_RADIUS}" '
        f'fromto="{px:.4f} {py:.4f} 0 {px:.4f} {py:.4f} {L.PEG_HEIGHT - L.PEG_RADIUS:.4f}" '
        f'{_STATIC} material="peg_{c}"/>'
        for j, ((px, py), c) in enumerate(zip(L.PEG_XY, L.PEG_COLOURS))
    )
    rings = "\n".join(_ring_body(i, c) for i, c in enumerate(L.RING_COLOURS))
    # condim 1 puts the proxy pairs in their own MJX collision group (groups are keyed by
    # geom types and condim), so the max_geom_pairs cull of ring-peg capsule pairs never drops them.
    pairs = "\n".join(
        f'    <pair geom1="ring{a}_p{pa}" geom2="ring{b}_p{pb}" condim="1" solref="{RING_RING_SOLREF}"/>'
        for a, b in itertools.combinations(range(len(L.RING_COLOURS)), 2)
        for pa in (0, 1)
        for pb in (0, 1)
    )
    mats = "\n".join(
        [f'    <material name="ring_{c}" rgba="{_rgba(c)}"/>' for c in L.RING_COLOURS]
        + [f'    <material name="peg_{c}" rgba="{_rgba(c)}"/>' for c in L.COLOUR_RGBA]
    )
    extra = ""
    if task == "saras":
        extra = saras_layout.extra_geoms_xml()
    cam = _xyaxes(L.CAMERA_POS, L.CAMERA_TARGET)
    cx, cy, cz = L.CAMERA_POS
    return f"""<mujoco model="peg_and_ring_{task}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" solver="Newton" iterations="{ITERATIONS}" ls_iterations="{LS_ITERATIONS}"
          cone="pyramidal" jacobian="dense" integrator="implicitfast">
    <flag warmstart="enable"/>
  </option>
  <custom>
    <numeric name="max_geom_pairs" data="{max_geom_pairs}"/>
  </custom>
  <visual>
    <global offwidth="720" offheight="576"/>
    <quality shadowsize="0" offsamples="0"/>
  </visual>
  <default>
    <geom friction="0.6 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"/>
  </default>
  <asset>
    <material name="table" rgba="0.55 0.50 0.45 1"/>
    <material name="board" rgba="0.92 0.92 0.88 1"/>
    <material name="metal" rgba="0.62 0.64 0.68 1"/>
    <material name="jaw" rgba="0.35 0.36 0.40 1"/>
{mats}
  </asset>
  <worldbody>
    <light name="top" pos="0 -0.05 0.6" dir="0 0.08 -1" directional="true" diffuse="0.8 0.8 0.8"/>
    <camera name="endoscope" pos="{cx:.4f} {cy:.4f} {cz:.4f}" xyaxes="{cam}" fovy="{L.CAMERA_FOVY}"/>
    <geom name="table" type="plane" size="0.4 0.4 0.01" {_TABLE} material="table"/>
    <geom name="board" type="box" size="{bx} {by} 0.0001" pos="0 0 0.0001" {_NOCOLL} material="board"/>
{pegs}
{extra}
{rings}
{_tool_bodies("L", 0)}
{_tool_bodies("R", 1)}
  </worldbody>
  <contact>
{pairs}
  </contact>
</mujoco>
"""


def asset_path(task: str = "spartan") -> str:
    return os.path.join(ASSET_DIR, f"{task}.xml")


@functools.cache
def load_model(task: str = "spartan") -> mujoco.MjModel:
    """The compiled MuJoCo model of ``task`` (from the committed asset)."""
    return mujoco.MjModel.from_xml_path(asset_path(task))


class Ids:
    """Static indices into the model (qpos/qvel addresses, mocap ids, geom ids)."""

    def __init__(self, m: mujoco.MjModel):
        n = len(L.RING_COLOURS)
        self.ring_body = np.array([m.body(f"ring{i}").id for i in range(n)])
        self.ring_qpos = np.array([m.jnt_qposadr[m.joint(f"ring{i}").id] for i in range(n)])
        self.ring_qvel = np.array([m.jnt_dofadr[m.joint(f"ring{i}").id] for i in range(n)])
        self.tip_mocap = np.array([m.body_mocapid[m.body(f"tip_{s}").id] for s in "LR"])
        self.jaw_mocap = np.array(
            [[m.body_mocapid[m.body(f"jaw_{s}{j}").id] for j in (0, 1)] for s in "LR"]
        )


def main():
    for task in ("spartan", "saras"):
        with open(asset_path(task), "w") as f:
            f.write(build_xml(task))
        print("wrote", asset_path(task))


if __name__ == "__main__":
    main()

"""Geometry of the SARAS cooperative handover on the peg board, in metres.

The SARAS task reuses the SPARTAN board (:mod:`sims.layout`: same pegs,
trocars and camera) and adds three visual-only geoms families (``contype 0``):

* a **target plate** of three coloured squares (red, green, blue) on the
  right half, where the assistant (right arm) delivers the ring. The squares
  sit at 120 degree spacing around ``PLATE_CENTRE``; the plate's
  **orientation** is one of ``N_ORIENT`` yaws (90 degree steps), drawn per
  recording, so the colour found at each place changes between recordings;
* an **exchange area** patch on the board under :data:`EXCHANGE_POINT`.

Why discrete orientations: static geoms are baked into the renderer's
per-camera background (:mod:`sims._render_scene`), so a continuous yaw would
recompile the renderer for every recording. Each orientation is its own MJCF
(:func:`sims.saras_scene.model_xml`; the committed ``sims/assets/saras.xml`` is orientation 0)
and its own cached :func:`sims.saras_scene.render_scene` (one compile each). Physics does not
see the squares, so one MJX model serves every orientation.

Rings: only one ring (red, green or blue) is in play per recording; the other
three are parked on the table far behind the board (``PARK_XY``), outside the
camera view even under the 20 degree camera cone, where they rest untouched.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from sims import layout as L

COLOURS = ("red", "green", "blue")  # ring colour ids 0, 1, 2 = ring indices in L.RING_COLOURS
RING_OF_COLOUR = np.array([L.RING_COLOURS.index(c) for c in COLOURS], np.int32)

N_ORIENT = 4
PLATE_CENTRE = np.array([0.086, -0.004], np.float32)
PLATE_RADIUS = 0.017  # square centres from the plate centre
SQUARE_HALF = 0.0105  # a ring (outer radius 9.5 mm) fits inside
SQUARE_Z = 0.0003  # just above the board top (2e-4): no z-fighting in either renderer
_SQUARE_ANGLE0 = np.deg2rad(np.array([90.0, 210.0, 330.0]))  # red, green, blue at orientation 0

EXCHANGE_POINT = L.EXCHANGE_POINT  # (3,) the handover point above the board centre
EXCHANGE_HALF = 0.012
EXCHANGE_RGBA = (0.62, 0.60, 0.74, 1.0)

# Where the surgeon presents the ring to the endoscope (toward the camera, up and forward).
SHOW_POINT = np.array([-0.035, -0.05, 0.07], np.float32)

# Initial ring centres: the surgeon's (left) half, clear of the pegs.
RING_AREA_LO = np.array([-0.085, -0.048], np.float32)
RING_AREA_HI = np.array([-0.026, 0.048], np.float32)
PEG_CLEARANCE = L.RING_RADIUS + L.RING_TUBE + L.PEG_RADIUS + 0.002

# Parked rings: far behind the board on the table (outside any camera of the cone).
PARK_XY = np.array([(-0.30, 0.34), (-0.10, 0.34), (0.10, 0.34), (0.30, 0.34)], np.float32)

MS_ARM, AS_ARM = 0, 1  # main surgeon = left arm, assistant = right arm
AS_HOME = L.TIP_HOME[AS_ARM]
MS_HOME = L.TIP_HOME[MS_ARM]


def orientation_yaw(orient):
    """Plate yaw (rad) of orientation id ``orient`` (int or traced)."""
    return 0.5 * jnp.pi * jnp.asarray(orient, jnp.float32)


def square_xy(orient) -> jnp.ndarray:
    """Centres (3, 2) of the red, green and blue squares for orientation ``orient``."""
    a = jnp.asarray(_SQUARE_ANGLE0, jnp.float32) + orientation_yaw(orient)
    return jnp.asarray(PLATE_CENTRE) + PLATE_RADIUS * jnp.stack([jnp.cos(a), jnp.sin(a)], -1)


def square_xy_np(orient: int) -> np.ndarray:
    a = _SQUARE_ANGLE0 + 0.5 * np.pi * orient
    return PLATE_CENTRE + PLATE_RADIUS * np.stack([np.cos(a), np.sin(a)], -1)


def extra_geoms_xml(orient: int = 0) -> str:
    """MJCF ``<geom>`` lines of the target squares and the exchange patch (visual only)."""
    yaw = 0.5 * np.pi * int(orient)
    c, s = np.cos(yaw), np.sin(yaw)
    lines = [
        f'    <geom name="exchange_area" type="box" size="{EXCHANGE_HALF} {EXCHANGE_HALF} 0.0001" '
        f'pos="{EXCHANGE_POINT[0]:.4f} {EXCHANGE_POINT[1]:.4f} {SQUARE_Z:.4f}" contype="0" '
        f'conaffinity="0" rgba="{" ".join(f"{v:g}" for v in EXCHANGE_RGBA)}"/>'
    ]
    for name, (x, y) in zip(COLOURS, square_xy_np(int(orient))):
        rgba = " ".join(f"{v:g}" for v in L.COLOUR_RGBA[name])
        lines.append(
            f'    <geom name="square_{name}" type="box" size="{SQUARE_HALF} {SQUARE_HALF} 0.0001" '
            f'pos="{x:.5f} {y:.5f} {SQUARE_Z:.4f}" xyaxes="{c:.6f} {s:.6f} 0 {-s:.6f} {c:.6f} 0" '
            f'contype="0" conaffinity="0" rgba="{rgba}"/>'
        )
    return "\n".join(lines)

"""Geometry of the SPARTAN peg-and-ring board, in metres (world frame: z up).

One place for every number that the scene, the operators, the labels, the
renderer and the closed loop share. The board lies on the table plane z = 0,
centred at the origin; the camera looks at it from the front (-y) and above.
"""

from __future__ import annotations

import numpy as np

# Board (a visual patch on the table; "outside the board" is the table beyond it).
BOARD_HALF = (0.09, 0.06)

# Pegs: two rows. Row 1 (far, +y): yellow, black, blue, black;
# row 2 (near, -y): black, green, black, red.
PEG_RADIUS = 0.0025
PEG_HEIGHT = 0.030
_PEG_X = (-0.054, -0.018, 0.018, 0.054)
_ROW_Y = (0.025, -0.025)
PEG_COLOURS = ("yellow", "black", "blue", "black", "black", "green", "black", "red")
PEG_XY = np.array([(x, y) for y in _ROW_Y for x in _PEG_X], dtype=np.float32)  # (8, 2)

# Rings: one per colour, a torus approximated by capsule segments.
RING_COLOURS = ("red", "green", "blue", "yellow")
RING_RADIUS = 0.008  # centre-line radius
RING_TUBE = 0.0015  # tube radius
RING_SEGMENTS = 8
RING_MASS = 0.002

COLOUR_RGBA = {
    "red": (0.85, 0.12, 0.10, 1.0),
    "green": (0.10, 0.65, 0.20, 1.0),
    "blue": (0.12, 0.30, 0.85, 1.0),
    "yellow": (0.95, 0.80, 0.10, 1.0),
    "black": (0.08, 0.08, 0.08, 1.0),
}

# Index of the peg of each colour (the black pegs are 1, 3, 4, 6).
PEG_OF_COLOUR = {c: PEG_COLOURS.index(c) for c in ("yellow", "blue", "green", "red")}
BLACK_PEGS = tuple(i for i, c in enumerate(PEG_COLOURS) if c == "black")

# Resting slots besides the pegs.
CENTRE_SLOTS = np.array([(-0.03, 0.0), (-0.01, 0.0), (0.01, 0.0), (0.03, 0.0)], np.float32)
CENTRE_HALF = (0.045, 0.012)  # a ring centre inside this box (and on the board) is "at the centre"
FREE_SLOTS = np.array([(-0.075, 0.0), (0.075, 0.0), (-0.036, 0.048), (0.036, -0.048)], np.float32)
OUTSIDE_SLOTS = np.array(
    [(-0.115, 0.025), (-0.115, -0.025), (0.115, 0.025), (0.115, -0.025)], np.float32
)

# Instruments: shaft through a fixed trocar (remote centre of motion) to the tip.
TROCARS = np.array([(-0.12, -0.05, 0.14), (0.12, -0.05, 0.14)], np.float32)  # left, right
SHAFT_RADIUS = 0.003
SHAFT_LENGTH = 0.26
JAW_LENGTH = 0.008
JAW_RADIUS = 0.0012
TIP_HOME = np.array([(-0.05, -0.02, 0.05), (0.05, -0.02, 0.05)], np.float32)
WORKSPACE_LO = np.array([-0.17, -0.12, 0.0015], np.float32)
WORKSPACE_HI = np.array([0.17, 0.12, 0.10], np.float32)

# Handover point between the arms (above the board centre).
EXCHANGE_POINT = np.array([0.0, 0.0, 0.045], np.float32)

# Main camera (the endoscope view): position and look-at target, vertical fov in degrees.
CAMERA_POS = np.array([0.0, -0.17, 0.21], np.float32)
CAMERA_TARGET = np.array([0.0, 0.0, 0.0], np.float32)
CAMERA_FOVY = 50.0


def side_of(x):
    """-1 for the left half, +1 for the right half, 0 near the middle (either arm)."""
    return np.where(x < -0.015, -1, np.where(x > 0.015, 1, 0))

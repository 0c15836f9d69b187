"""SARAS model kinematics: the 8 numbers per frame that the networks and the probes read.

Per arm (left = surgeon, right = assistant): tip x, y, z and gripper opening, as the arms'
sensors read them (``tip_meas``, ``grip_meas``; the exact state in recordings without
them), centred and scaled by :data:`KIN_CENTRE` / :data:`KIN_SCALE`. The closed loop
(:mod:`jspartan.loop`) normalises its live readings with the same constants.
"""

from __future__ import annotations

import numpy as np

# Normalisation of (x, y, z, grip opening): (value - centre) / scale.
KIN_CENTRE = np.array([0.0, 0.0, 0.05, 0.5], np.float32)
KIN_SCALE = np.array([0.1, 0.1, 0.05, 0.5], np.float32)


def kinematics_of(ep: dict) -> np.ndarray:
    """(T, 8) model kinematics of one recording's arrays (see the module docstring)."""
    tip, grip = ep.get("tip_meas", ep["tip"]), ep.get("grip_meas", ep["grip"])
    kin = np.concatenate([tip[:, :, :3], grip[:, :, None]], -1)  # (T, 2, 4)
    return ((kin - KIN_CENTRE) / KIN_SCALE).reshape(len(kin), 8).astype(np.float32)

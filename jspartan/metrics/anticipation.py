"""Phase anticipation: time-to-next-phase targets and the Rivoir et al. MAEs.

Reference: Rivoir et al., "Rethinking Anticipation Tasks" (MICCAI 2020) and
their evaluation script, which the SPARTAN paper follows ([24]). For each
phase c, with horizon H (minutes) and target tau (minutes):

* ``inMAE``: frames with 0 < tau < H (the phase comes within the horizon);
* ``oMAE``: frames with tau == H (out of horizon; the reference's outMAE);
* ``wMAE`` = (inMAE + oMAE) / 2;
* ``eMAE``: 0 < tau < 0.1 H (the phase is imminent);
* ``pMAE``: frames whose *prediction* lies in (0.1 H, 0.9 H) (the model is
  anticipating);
* ``dMAE``: 0.9 H < tau < H, ``mMAE``: 0.1 H < tau < 0.9 H;
* ``MAE``: all frames.

Frames where the phase is active (tau == 0) are in none of the in/out sets.
Each MAE is computed per phase, pooled over the frames of all test videos,
then averaged over the phases where it is defined (nanmean): a phase with no
frame in a set is NaN there and reported as such in ``per_phase``.
"""

from __future__ import annotations

import warnings

import numpy as np

from jspartan.metrics import _checks as C

SETS = ("inMAE", "oMAE", "eMAE", "pMAE", "dMAE", "mMAE", "MAE")


def horizon_frames(horizon_min: float, fps: float) -> int:
    """The horizon as an integer number of frames; raises if not integral."""
    if not np.isfinite(horizon_min) or horizon_min <= 0:
        C.fail("horizon_min", f"must be a positive number of minutes, got {horizon_min}")
    if not np.isfinite(fps) or fps <= 0:
        C.fail("fps", f"must be positive, got {fps}")
    hf = horizon_min * 60.0 * fps
    if abs(hf - round(hf)) > 1e-6:
        C.fail("horizon_min", f"horizon_min * 60 * fps = {hf} must be a whole number of frames")
    return int(round(hf))


def anticipation_targets(phase_labels, n_phases: int, horizon_min: float, fps: float) -> np.ndarray:
    """Per-phase time to the next occurrence of that phase, clipped to H.

    Built from integer frame counts, so out-of-horizon frames are exactly
    ``horizon_min`` and the ``== H`` test in :func:`anticipation_mae` is exact.

    Args:
      phase_labels: (T,) int phase per frame of one video, in [0, n_phases).
      n_phases: number of phases C.
      horizon_min: horizon H in minutes (H * 60 * fps must be an integer).
      fps: frame rate of ``phase_labels``.

    Returns:
      (T, C) float64 minutes: 0 where phase c is active, the time until its
      next start in (0, H) when it comes within H, else H (including after
      its last occurrence).
    """
    y = C.as_labels(phase_labels, "phase_labels", 1, n_classes=n_phases)
    hf = horizon_frames(horizon_min, fps)
    t = np.arange(len(y))
    big = len(y) + hf
    # Next frame at or after t where phase c is active: a reversed running min.
    idx = np.where(y[:, None] == np.arange(n_phases)[None], t[:, None], big)
    nxt = np.minimum.accumulate(idx[::-1], axis=0)[::-1]
    frames = np.minimum(nxt - t[:, None], hf)
    out = frames / (60.0 * fps)
    out[frames == hf] = horizon_min  # exact, whatever the float rounding above
    return out


def anticipation_mae(targets, preds, horizon_min: float) -> dict:
    """inMAE, oMAE, wMAE, eMAE, pMAE (and dMAE, mMAE, MAE), in minutes.

    Args:
      targets: (N, C) ground-truth minutes from :func:`anticipation_targets`,
        frames of all test videos stacked.
      preds: (N, C) predicted minutes.
      horizon_min: the horizon H used to build ``targets``.

    Returns:
      dict with one float per name in ``SETS`` plus ``wMAE`` (averaged over
      phases), and ``per_phase``: a dict of (C,) arrays for the same names
      and ``n_in``/``n_out`` frame counts.
    """
    t = C.as_scores(targets, "targets", 2)
    p = C.as_scores(preds, "preds", 2)
    C.same_shape("targets", t, "preds", p)
    if not np.isfinite(horizon_min) or horizon_min <= 0:
        C.fail("horizon_min", f"must be a positive number of minutes, got {horizon_min}")
    h = float(horizon_min)
    if t.min() < 0 or t.max() > h:
        C.fail("targets", f"must lie in [0, {h}]; build them with anticipation_targets")
    err = np.abs(p - t)
    masks = {
        "inMAE": (t > 0) & (t < h),
        "oMAE": t == h,
        "eMAE": (t > 0) & (t < 0.1 * h),
        "pMAE": (p > 0.1 * h) & (p < 0.9 * h),
        "dMAE": (t > 0.9 * h) & (t < h),
        "mMAE": (t > 0.1 * h) & (t < 0.9 * h),
        "MAE": np.ones_like(t, dtype=bool),
    }
    per = {}
    with np.errstate(invalid="ignore", divide="ignore"):
        for name, m in masks.items():
            per[name] = (err * m).sum(axis=0) / m.sum(axis=0)
    per["wMAE"] = (per["inMAE"] + per["oMAE"]) / 2
    per["n_in"] = masks["inMAE"].sum(axis=0)
    per["n_out"] = masks["oMAE"].sum(axis=0)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for name in SETS:
            out[name] = float(np.nanmean(per[name]))
    out["wMAE"] = (out["inMAE"] + out["oMAE"]) / 2
    out["per_phase"] = per
    return out

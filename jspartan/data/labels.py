"""Label views of a stored episode: annotation-rate sampling, triplet ids, action ids."""

from __future__ import annotations

import numpy as np

from sims import vocab


def label_stride(fps: float, label_hz: float) -> int:
    return max(1, int(round(fps / label_hz)))


def sample_labels(arrays: dict, fps: float, label_hz: float) -> dict:
    """The episode's per-frame arrays sampled at the annotation rate (frames 0, s, 2s, ...)."""
    s = label_stride(fps, label_hz)
    return {k: v[::s] for k, v in arrays.items() if np.ndim(v) > 0}


def arm_action_ids(verb: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Single-arm action id ``verb * (U + 1) + target``; the null action is the idle pair."""
    return verb.astype(np.int32) * (vocab.NULL_TARGET + 1) + target.astype(np.int32)


NULL_ACTION = int(vocab.NULL_VERB * (vocab.NULL_TARGET + 1) + vocab.NULL_TARGET)


def triplet_ids(verb: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(T, 2) per-arm triplet ids into ``vocab.TRIPLETS`` (-1 when the arm is idle)."""
    out = -np.ones(verb.shape, np.int32)
    for arm in range(2):
        for t in range(len(verb)):
            v, g = int(verb[t, arm]), int(target[t, arm])
            if v != vocab.NULL_VERB:
                out[t, arm] = vocab.TRIPLET_INDEX.get((arm, v, g), -1)
    return out


def segments(x: np.ndarray):
    """Run-length segments of a 1-D label array: list of (label, start, length)."""
    if len(x) == 0:
        return []
    change = np.flatnonzero(np.diff(x)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(x)]])
    return [(x[s], s, e - s) for s, e in zip(starts, ends)]

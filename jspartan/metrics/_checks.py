"""Input validation shared by the metrics.

Every metric checks its inputs up front and raises a ``ValueError`` (the
:class:`common.errors.UserError` subclass, so the CLI prints it cleanly)
that names the offending argument; a metric never returns a NaN because an
input was malformed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from common.errors import UserError


def fail(name: str, problem: str) -> None:
    """Raises the standard bad-input error for argument ``name``."""
    raise UserError(f"argument '{name}': {problem}")


def as_array(x, name: str, ndim: int | None = None) -> np.ndarray:
    """Converts to a numpy array (JAX arrays included) and checks its rank."""
    try:
        a = np.asarray(x)
    except Exception as e:  # ragged lists and the like
        fail(name, f"cannot be converted to an array ({e})")
    if ndim is not None and a.ndim != ndim:
        fail(name, f"expected a {ndim}-d array, got shape {a.shape}")
    return a


def as_labels(x, name: str, ndim: int = 1, n_classes: int | None = None) -> np.ndarray:
    """Integer labels of rank ``ndim``, optionally checked to lie in [0, n_classes)."""
    a = as_array(x, name, ndim)
    if a.size == 0:
        fail(name, "is empty (no frames)")
    if a.dtype.kind == "b":
        a = a.astype(np.int64)
    elif a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            fail(name, "must hold integer labels (got non-integer or NaN values)")
        a = a.astype(np.int64)
    elif a.dtype.kind not in "iu":
        fail(name, f"must hold integer labels (got dtype {a.dtype})")
    if n_classes is not None and (a.min() < 0 or a.max() >= n_classes):
        fail(name, f"labels must lie in [0, {n_classes}), got range [{a.min()}, {a.max()}]")
    return a.astype(np.int64, copy=False)


def as_scores(x, name: str, ndim: int) -> np.ndarray:
    """Finite float64 scores of rank ``ndim``."""
    a = as_array(x, name, ndim)
    if a.size == 0:
        fail(name, "is empty (no frames)")
    if a.dtype.kind not in "biuf":
        fail(name, f"must be numeric (got dtype {a.dtype})")
    a = a.astype(np.float64, copy=False)
    if not np.all(np.isfinite(a)):
        fail(name, "contains NaN or infinite values")
    return a


def as_binary(x, name: str, ndim: int) -> np.ndarray:
    """A 0/1 indicator array of rank ``ndim`` as int8."""
    a = as_array(x, name, ndim)
    if a.size == 0:
        fail(name, "is empty (no frames)")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        fail(name, "contains NaN or infinite values")
    if not np.all((a == 0) | (a == 1)):
        fail(name, "must be a 0/1 indicator array")
    return a.astype(np.int8, copy=False)


def same_len(name_a: str, a: np.ndarray, name_b: str, b: np.ndarray) -> None:
    """Checks that two arrays have the same number of frames (axis 0)."""
    if a.shape[0] != b.shape[0]:
        fail(name_b, f"has {b.shape[0]} frames but '{name_a}' has {a.shape[0]}")


def same_shape(name_a: str, a: np.ndarray, name_b: str, b: np.ndarray) -> None:
    """Checks that two arrays have the same shape."""
    if a.shape != b.shape:
        fail(name_b, f"has shape {b.shape} but '{name_a}' has shape {a.shape}")


def video_slices(video_ids, n: int, name: str = "video_ids") -> list[slice]:
    """Splits ``n`` frames into per-video slices.

    Args:
      video_ids: (n,) ints, or None for a single video. Each video's frames
        must be contiguous (frames of a video stored together, in time order).
      n: number of frames.

    Returns:
      One slice per video, in order of appearance.
    """
    if video_ids is None:
        return [slice(0, n)]
    v = as_array(video_ids, name, 1)
    if v.shape[0] != n:
        fail(name, f"has {v.shape[0]} entries but there are {n} frames")
    change = np.flatnonzero(v[1:] != v[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [n]])
    if len(np.unique(v[starts])) != len(starts):
        fail(name, "each video's frames must be contiguous (sort frames by video first)")
    return [slice(int(s), int(e)) for s, e in zip(starts, ends)]


def per_video(x, video_ids, name: str, conv, **kw) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Accepts either a list of per-video arrays or one array plus ``video_ids``.

    Returns:
      The list of per-video arrays (each converted by ``conv``) and the
      concatenated array.
    """
    if isinstance(x, Sequence) and not isinstance(x, str | bytes) and len(x) > 0:
        if not all(hasattr(e, "__len__") for e in x):
            x = np.asarray(x)
        else:
            if video_ids is not None:
                fail("video_ids", f"give either a list of videos for '{name}' or video_ids")
            vids = [conv(e, f"{name}[{i}]", **kw) for i, e in enumerate(x)]
            return vids, np.concatenate(vids)
    if isinstance(x, Sequence) and len(x) == 0:
        fail(name, "is empty (no videos)")
    a = conv(x, name, **kw)
    return [a[s] for s in video_slices(video_ids, a.shape[0])], a

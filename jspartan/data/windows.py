"""Windows over episodes at the label rate, batched as whole frame sequences.

The SPARTAN network sees windows of T long frames (the last Ts of them feed
the short branch) sampled at the annotation rate (1 Hz: one frame every
``stride = fps / label_hz`` stored frames). Overlapping windows share frames,
so a batch is made of **chunks**: C consecutive label-rate frames whose
embeddings are computed once, and the P = C - T + 1 windows ending at the
chunk's last P frames are gathered from those embeddings
(:func:`window_index`). Each frame thus goes through the backbone once per
chunk instead of once per window.

The padding rule of :mod:`jspartan.models.inputs` applies: the past before an
episode's first frame repeats frame 0, which here is index clipping. A chunk
may start before frame 0 or run past the end; prediction positions outside
the episode get ``mask == 0``.

Training labels come from the stored 10 Hz arrays at the sampled frames; the
anticipation targets are built at 10 Hz (``anticipation_targets(fps=10)``),
so a chunk sampled at a random sub-stride offset (temporal augmentation)
still gets exact targets.
"""

from __future__ import annotations

import numpy as np

from jspartan.data import dataset as D
from jspartan.data.labels import label_stride
from jspartan.metrics import anticipation_targets

STATE_FIELDS = ("ring_pos", "ring_quat", "tip", "grip")
LABEL_FIELDS = ("phase", "verb", "target")


def load_episodes(root: str, indices, n_phases: int, horizon_min: float, fps: float) -> list:
    """Stored episodes as dicts of state and label arrays plus ``ant`` (T, C) minutes."""
    out = []
    for i in indices:
        e = D.read_episode(root, int(i))
        ep = {k: np.asarray(e[k], np.float32) for k in STATE_FIELDS}
        ep.update({k: np.asarray(e[k], np.int32) for k in LABEL_FIELDS})
        ep["ant"] = anticipation_targets(ep["phase"], n_phases, horizon_min, fps).astype(np.float32)
        ep["index"] = int(i)
        out.append(ep)
    return out


def window_index(chunk_len: int, long_len: int) -> np.ndarray:
    """(P, T) indices into a chunk: row p is the window ending at chunk frame p + T - 1."""
    p = chunk_len - long_len + 1
    if p < 1:
        raise ValueError(f"chunk_len {chunk_len} must be >= long_len {long_len}")
    return np.arange(p)[:, None] + np.arange(long_len)[None, :]


def episode_window_index(n: int, long_len: int) -> np.ndarray:
    """(n, T) indices of the window ending at every frame of an n-frame sequence (padding rule)."""
    return np.maximum(np.arange(n)[:, None] - long_len + 1 + np.arange(long_len)[None, :], 0)


def label_frames(n_frames: int, stride: int, offset: int = 0) -> np.ndarray:
    """Stored-frame indices of the label-rate frames ``offset, offset + stride, ...``."""
    return np.arange(offset, n_frames, stride)


class ChunkSampler:
    """Deterministic batches of chunks: ``batch(step)`` depends only on (seed, step).

    That makes resuming exact without saving sampler state: a resumed run
    draws the same batches as an uninterrupted one.

    Args:
      episodes: output of :func:`load_episodes`.
      batch_size: chunks per batch B.
      chunk_len: label-rate frames per chunk C.
      long_len: window length T.
      fps, label_hz: stored frame rate and label rate (stride = fps / label_hz).
      seed: sampling seed.
      offset_jitter: sample each chunk at a random offset within the stride.
      draw_offsets: frames come from a frame cache of K = len(draw_offsets) draws:
        each chunk picks a draw d and uses its offset ``draw_offsets[d]`` (instead
        of ``offset_jitter``), and the batch also holds ``episode`` (B,) positions
        in ``episodes``, ``draw`` (B,) and ``label_index`` (B, C) label-rate frame
        indices (:func:`training.frame_cache.cached_batch`).
    """

    def __init__(
        self,
        episodes,
        batch_size: int,
        chunk_len: int,
        long_len: int,
        fps: float,
        label_hz: float,
        seed: int = 0,
        offset_jitter: bool = True,
        draw_offsets: tuple[int, ...] | None = None,
    ):
        if not episodes:
            raise ValueError("no training episodes")
        self.episodes = episodes
        self.batch_size, self.chunk_len, self.long_len = batch_size, chunk_len, long_len
        self.stride = label_stride(fps, label_hz)
        self.seed, self.offset_jitter = seed, offset_jitter
        self.draw_offsets = None if draw_offsets is None else tuple(int(o) for o in draw_offsets)
        self.windows = window_index(chunk_len, long_len)
        self.n_pred = self.windows.shape[0]
        n_lab = np.array([len(label_frames(len(e["phase"]), self.stride)) for e in episodes])
        self.weights = n_lab / n_lab.sum()
        self.label_frames = int(n_lab.sum())

    @property
    def steps_per_epoch(self) -> int:
        """Steps whose prediction positions add up to the training label frames once."""
        return max(1, int(np.ceil(self.label_frames / (self.batch_size * self.n_pred))))

    def _chunk(self, rng: np.random.Generator):
        pos = int(rng.choice(len(self.episodes), p=self.weights))
        e = self.episodes[pos]
        n10 = len(e["phase"])
        draw = 0
        if self.draw_offsets is not None:
            draw = int(rng.integers(len(self.draw_offsets)))
            off = self.draw_offsets[draw]
        else:
            off = int(rng.integers(self.stride)) if self.offset_jitter else 0
        off = min(off, n10 - 1)
        n = len(label_frames(n10, self.stride, off))
        t = self.long_len
        s = int(rng.integers(-(t - 1), max(-(t - 1), n - t) + 1))
        k = s + np.arange(self.chunk_len)  # label-frame index of each chunk frame
        frames = off + self.stride * np.clip(k, 0, n - 1)
        kp = k[t - 1 :]
        mask = ((kp >= 0) & (kp < n)).astype(np.float32)
        fp = off + self.stride * np.clip(kp, 0, n - 1)
        states = {f: e[f][frames] for f in STATE_FIELDS}
        labels = {f: e[f][fp] for f in LABEL_FIELDS}
        labels["ant"] = e["ant"][fp]
        labels["mask"] = mask
        where = {"episode": pos, "draw": draw, "label_index": np.clip(k, 0, n - 1)}
        return states, labels, where

    def batch(self, step: int) -> dict:
        """``states`` (B, C, ...) of the chunk frames and ``labels`` (B, P, ...) with ``mask``
        (plus ``episode``, ``draw``, ``label_index`` with ``draw_offsets``)."""
        rng = np.random.default_rng([self.seed, int(step)])
        chunks = [self._chunk(rng) for _ in range(self.batch_size)]
        stack = lambda j: {k: np.stack([c[j][k] for c in chunks]) for k in chunks[0][j]}
        out = {"states": stack(0), "labels": stack(1)}
        if self.draw_offsets is not None:
            out.update(stack(2))
        return out

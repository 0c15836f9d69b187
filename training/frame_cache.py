"""Render once, train many epochs: label-rate frames of a dataset, cached as uint8 on disk.

On a CPU the ray caster is most of a SPARTAN training step, and an epoch
renders every label-rate frame again. The cache renders each label-rate frame
of an episode once per **augmentation draw** (``train.cache_draws`` = K
draws) and training reads them back memory-mapped.

Draw ``d`` of episode ``i``:

* label-rate frames at offset ``o_d`` within the stride (``o_d = d * stride //
  K`` with ``train.offset_jitter``, else 0), so the K draws also cover K
  sub-stride offsets (the temporal augmentation of the on-the-fly path);
* one set of render params for the whole episode and a noise key per frame,
  both from ``draw_key(cache_seed, i, d)`` exactly as
  :func:`training.pipeline.render_chunk` derives them from a chunk key: the
  cached frames are ``to_uint8(render_chunk(states, draw_key(...)))`` of the
  episode's label-rate states (a test checks the equality).

Layout: ``DATA/frame_cache/<key>/`` with ``ep00012_d1.npy`` per (episode, draw)
and ``key.json``. ``<key>`` hashes everything the pixels depend on (the
dataset's config and episode checksums, frame size, renderer, render ranges,
augmentation switch, K, offsets and seed), so a changed dataset or setting
names another directory and a stale cache is never read; ``key.json`` is
checked again on open. Every file is written to a temporary name and renamed,
so a killed run leaves only whole files and the next run renders the rest.
"""

from __future__ import annotations

import hashlib
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from common.errors import UserError
from jspartan import files
from jspartan.data import dataset as D
from jspartan.data import windows as W
from jspartan.data.labels import label_stride
from training import pipeline as PL
from training.checkpoint import dataset_fingerprint

CACHE_DIR = "frame_cache"
KEY_FILE = "key.json"
FORMAT = 1


def draw_offsets(stride: int, draws: int, offset_jitter: bool) -> tuple[int, ...]:
    """Sub-stride offset of each draw: spread over the stride with jitter, else all 0."""
    if draws < 1:
        raise UserError(f"train.cache_draws must be >= 1 to use the frame cache, got {draws}")
    return tuple((d * stride) // draws if offset_jitter else 0 for d in range(draws))


def key_record(cfg, manifest: dict) -> dict:
    """Everything the cached pixels depend on (hashed into the cache directory name)."""
    tc = cfg.train
    stride = label_stride(float(manifest["fps"]), float(manifest["label_hz"]))
    draws = int(tc.cache_draws)
    return {
        "format": FORMAT,
        "dataset": dataset_fingerprint(manifest),
        "image_size": [int(v) for v in cfg.model.image_size],
        "renderer": str(tc.renderer),
        "randomize": bool(tc.augment),
        "render": cfg.render.to_dict() if "render" in cfg else None,
        "draws": draws,
        "offsets": list(draw_offsets(stride, draws, bool(tc.offset_jitter))),
        "stride": stride,
        "seed": int(tc.cache_seed),
    }


def cache_key(record: dict) -> str:
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]


def draw_key(seed: int, episode: int, draw: int) -> jax.Array:
    """The chunk key of draw ``draw`` of episode ``episode`` (see the module docstring)."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), episode), draw)


def to_uint8(images) -> np.ndarray:
    """float [0, 1] images -> uint8 (round to nearest), the cache's storage."""
    return np.asarray(jnp.round(jnp.clip(images, 0.0, 1.0) * 255.0).astype(jnp.uint8))


def _file(i: int, d: int) -> str:
    return f"ep{i:05d}_d{d}.npy"


def _atomic_save(path: str, array: np.ndarray) -> None:
    with files.atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array)
            f.flush()
            os.fsync(f.fileno())


class FrameCache:
    """The cache of one (dataset, config): ``frames(i, d)`` is (N, H, W, 3) uint8, mmapped.

    Build it with :meth:`ensure` (renders what is missing) or open a finished one
    with :meth:`open`; both refuse a directory whose ``key.json`` differs.
    """

    def __init__(self, root: str, record: dict):
        self.root, self.record = root, record
        self.offsets = tuple(record["offsets"])
        self.stride = int(record["stride"])
        self._maps: dict = {}

    @staticmethod
    def location(data: str, record: dict) -> str:
        return os.path.join(data, CACHE_DIR, cache_key(record))

    @classmethod
    def open(cls, data: str, cfg, manifest: dict) -> FrameCache:
        record = key_record(cfg, manifest)
        root = cls.location(data, record)
        path = os.path.join(root, KEY_FILE)
        if os.path.exists(path):
            with open(path) as f:
                if json.load(f) != record:
                    raise UserError(
                        f"frame cache '{root}' was written for other settings: delete it and "
                        "re-run to render it again"
                    )
        return cls(root, record)

    def has(self, i: int, d: int) -> bool:
        return os.path.exists(os.path.join(self.root, _file(i, d)))

    def frames(self, i: int, d: int) -> np.ndarray:
        """(N, H, W, 3) uint8 label-rate frames of episode ``i``, draw ``d`` (memory-mapped)."""
        if (i, d) not in self._maps:
            path = os.path.join(self.root, _file(i, d))
            if not os.path.exists(path):
                raise UserError(
                    f"frame cache '{self.root}' lacks episode {i} draw {d}: re-run the training "
                    "command to render it"
                )
            self._maps[(i, d)] = np.load(path, mmap_mode="r")
        return self._maps[(i, d)]

    def ensure(self, cfg, data: str, episodes, batch: int = 64, log=None) -> FrameCache:
        """Renders every missing (episode, draw) of ``episodes``; returns self."""
        os.makedirs(self.root, exist_ok=True)
        files.atomic_write_bytes(
            os.path.join(self.root, KEY_FILE),
            json.dumps(self.record, indent=1, sort_keys=True).encode(),
        )
        todo = [(int(i), d) for i in episodes for d in range(len(self.offsets))]
        todo = [(i, d) for i, d in todo if not self.has(i, d)]
        if not todo:
            return self
        h, w = self.record["image_size"]
        randomize, renderer = self.record["randomize"], self.record["renderer"]
        render_cfg = _render_ranges(cfg)
        fn = jax.jit(lambda s, p, k: PL.render_frames(s, p, k, h, w, renderer))
        inputs = jax.jit(
            lambda key, n: PL.chunk_render_inputs(key, n, randomize, render_cfg), static_argnums=1
        )
        for n_done, (i, d) in enumerate(todo):
            ep = D.read_episode(data, i)
            idx = W.label_frames(
                len(ep["phase"]), self.stride, min(self.offsets[d], len(ep["phase"]) - 1)
            )
            states = {k: np.asarray(ep[k][idx], np.float32) for k in W.STATE_FIELDS}
            params, keys = inputs(draw_key(self.record["seed"], i, d), len(idx))
            out = np.empty((len(idx), h, w, 3), np.uint8)
            for s in range(0, len(idx), batch):
                sl = slice(s, min(s + batch, len(idx)))
                n = sl.stop - sl.start
                part = {k: _pad(v[sl], batch) for k, v in states.items()}
                img = fn(part, params, _pad(np.asarray(keys[sl]), batch))
                out[sl] = to_uint8(img)[:n]
            _atomic_save(os.path.join(self.root, _file(i, d)), out)
            if log:
                log(f"  frame cache: episode {i} draw {d} ({n_done + 1}/{len(todo)})")
        return self


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` padded to ``n`` rows by repeating its last (one compile for every batch)."""
    return np.concatenate([a, np.repeat(a[-1:], n - len(a), 0)])


def _render_ranges(cfg):
    """The domain randomisation ranges of the config (``render.dr``), or the renderer's."""
    return cfg.render.get("dr") if "render" in cfg else None


def cached_batch(cache: FrameCache, batch: dict, episode_ids) -> dict:
    """A :class:`~jspartan.data.windows.ChunkSampler` batch with ``frames`` (B, C, H, W, 3)
    uint8 gathered from the cache instead of ``states``."""
    frames = np.stack(
        [
            cache.frames(int(episode_ids[e]), int(d))[k]
            for e, d, k in zip(batch["episode"], batch["draw"], batch["label_index"])
        ]
    )
    return {"labels": batch["labels"], "frames": frames}

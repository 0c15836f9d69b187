"""The SPARTAN frame cache (``training.frame_cache``) on a small synthetic dataset.

* Every cached (episode, draw) equals the on-the-fly path for the same key:
  ``to_uint8(render_chunk(label-rate states at the draw's offset, draw_key))``.
* A changed key (another frame size, draw count, seed or dataset) names another
  cache directory: the old frames are not read, and a directory whose
  ``key.json`` differs is refused.
* A training batch of cached frames holds exactly the cached frames of the
  sampled (episode, draw, label index).
"""

import json
import os

import jax
import numpy as np
import pytest

from common.errors import UserError
from jspartan.config import load_config
from jspartan.data import dataset as D
from jspartan.data import windows as W
from training import frame_cache as FC
from training import pipeline as PL
from training.synthetic import write_synthetic_dataset

SETS = ["train.cache_draws=2", "model.image_size=16,16"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("cache") / "data")
    write_synthetic_dataset(root, n_episodes=3, n_frames=45, users=2)
    return root


def _cfg(*extra):
    return load_config("configs/spartan.py:tiny", SETS + list(extra))


def test_cached_frames_equal_on_the_fly_rendering(data):
    cfg = _cfg()
    manifest = D.open_dataset(data)
    cache = FC.FrameCache.open(data, cfg, manifest).ensure(cfg, data, [0, 1], batch=4)
    assert cache.offsets == (0, 5)  # 10 Hz states, 1 Hz labels, two draws
    h, w = cfg.model.image_size
    render = jax.jit(lambda s, k: PL.render_chunk(s, k, h, w, True, None, cfg.train.renderer))
    for i in (0, 1):
        ep = D.read_episode(data, i)
        for d, off in enumerate(cache.offsets):
            idx = W.label_frames(len(ep["phase"]), cache.stride, off)
            states = {k: np.asarray(ep[k][idx], np.float32) for k in W.STATE_FIELDS}
            ref = FC.to_uint8(render(states, FC.draw_key(cfg.train.cache_seed, i, d)))
            got = np.asarray(cache.frames(i, d))
            assert got.dtype == np.uint8 and got.shape == ref.shape
            np.testing.assert_array_equal(got, ref)
    # the two draws differ (camera, light, offset)
    assert not np.array_equal(cache.frames(0, 0)[:4], cache.frames(0, 1)[:4])


def test_a_changed_key_is_not_read(data):
    manifest = D.open_dataset(data)
    base = FC.FrameCache.open(data, _cfg(), manifest).ensure(_cfg(), data, [0])
    for extra in (
        ["model.image_size=12,12"],
        ["train.cache_draws=3"],
        ["train.cache_seed=1"],
        ["train.augment=False"],
    ):
        other = FC.FrameCache.open(data, _cfg(*extra), manifest)
        assert other.root != base.root
        assert not other.has(0, 0)
        with pytest.raises(UserError, match="lacks episode 0"):
            other.frames(0, 0)
    changed = json.loads(json.dumps(manifest))
    changed["episodes"][0]["sha256"] = "0" * 64
    assert FC.FrameCache.open(data, _cfg(), changed).root != base.root
    # A directory whose key.json does not match its name is refused.
    path = os.path.join(base.root, FC.KEY_FILE)
    with open(path) as f:
        good = f.read()
    with open(path, "w") as f:
        json.dump({"format": -1}, f)
    with pytest.raises(UserError, match="other settings"):
        FC.FrameCache.open(data, _cfg(), manifest)
    with open(path, "w") as f:
        f.write(good)


def test_cached_batch_gathers_the_sampled_frames(data):
    cfg = _cfg()
    manifest = D.open_dataset(data)
    cache = FC.FrameCache.open(data, cfg, manifest).ensure(cfg, data, [1, 2])
    eps = W.load_episodes(data, [1, 2], 6, 2.0, 10.0)
    sampler = W.ChunkSampler(eps, 3, 8, 6, 10.0, 1.0, seed=0, draw_offsets=cache.offsets)
    raw = sampler.batch(5)
    b = FC.cached_batch(cache, raw, [1, 2])
    assert b["frames"].shape == (3, 8, 16, 16, 3) and b["frames"].dtype == np.uint8
    for j in range(3):
        i = [1, 2][raw["episode"][j]]
        np.testing.assert_array_equal(
            b["frames"][j], cache.frames(i, raw["draw"][j])[raw["label_index"][j]]
        )
    # labels are those of the frames at the draw's offset
    off = cache.offsets[raw["draw"][0]]
    ep = eps[raw["episode"][0]]
    k = raw["label_index"][0][cfg.model.long_len - 1 :]
    np.testing.assert_array_equal(raw["labels"]["phase"][0], ep["phase"][off + cache.stride * k])

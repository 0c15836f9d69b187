"""Bring-your-own-recordings path: a small MP4 made here plus an annotation CSV.

Compared: the converted frames against the frames written (colour of each
frame's solid fill survives H.264 within a few levels) and the per-frame
labels against the hand-worked alignment rule (latest annotation at or before
the frame).
"""

import os
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

from common.errors import UserError
from jspartan.data import videos
from sims import vocab


def _video(path, n=20, fps=10):
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=1, quality=9) as w:
        for i in range(n):
            img = np.zeros((48, 64, 3), np.uint8)
            img[..., 0] = 10 * i  # red ramps with the frame index
            w.append_data(img)


CSV = """time_s,phase,left_verb,left_target,right_verb,right_target
0.0,0,reach,red_ring,idle,
0.55,1,grasp,red_ring,reach,left_arm
1.5,2,idle,,release,green_peg
"""


def test_convert_and_load(tmp_path):
    _video(tmp_path / "v.mp4")
    (tmp_path / "a.csv").write_text(CSV)
    entry = videos.convert(
        str(tmp_path / "v.mp4"), str(tmp_path / "a.csv"), str(tmp_path / "ds"), size=32
    )
    assert entry["frames"] == 20
    ep = videos.load_episode(str(tmp_path / "ds"), 0)
    assert ep["frames"].shape == (20, 32, 32, 3) and ep["frames"].dtype == np.uint8
    red = ep["frames"][:, 16, 16, 0].astype(int)
    assert np.all(np.abs(red - 10 * np.arange(20)) <= 6)
    # 10 fps: frames 0-5 (t <= 0.5) row 0; 6-14 (0.6..1.4 s) row 1; 15-19 row 2.
    want = np.array([0] * 6 + [1] * 9 + [2] * 5)
    np.testing.assert_array_equal(ep["phase"], want)
    assert ep["verb"][0, 0] == vocab.VERBS.index("reach") and ep["verb"][0, 1] == vocab.NULL_VERB
    assert ep["target"][7, 1] == vocab.TARGETS.index("left_arm")
    assert ep["verb"][16, 0] == vocab.NULL_VERB and ep["target"][16, 0] == vocab.NULL_TARGET
    assert ep["target"][16, 1] == vocab.TARGETS.index("green_peg")


@pytest.mark.parametrize(
    "text, msg",
    [
        ("time_s,phase\n0,0\n", "needs columns"),
        (
            "time_s,phase,left_verb,left_target,right_verb,right_target\n0,9,reach,red_ring,idle,\n",
            "phase 9",
        ),
        (
            "time_s,phase,left_verb,left_target,right_verb,right_target\n0,0,poke,red_ring,idle,\n",
            "line 2",
        ),
        (
            "time_s,phase,left_verb,left_target,right_verb,right_target\n0.5,0,reach,red_ring,idle,\n",
            "first annotation",
        ),
    ],
)
def test_bad_annotations(tmp_path, text, msg):
    _video(tmp_path / "v.mp4", n=5)
    (tmp_path / "a.csv").write_text(text)
    with pytest.raises(UserError, match=msg):
        videos.convert(str(tmp_path / "v.mp4"), str(tmp_path / "a.csv"), str(tmp_path / "ds"))
    assert not os.path.exists(tmp_path / "ds" / "manifest.json")


def _convert_cli(video, labels, out, *extra):
    """``jspartan convert-video`` in a subprocess (the installed CLI entry point's module)."""
    argv = ["--video", str(video), "--labels", str(labels), "--out", str(out), *extra]
    return subprocess.run(
        [sys.executable, "-m", "jspartan.cli", "convert-video", *argv],
        capture_output=True,
        text=True,
    )


def test_cli(tmp_path):
    _video(tmp_path / "v.mp4", n=5)
    (tmp_path / "a.csv").write_text(CSV)
    r = _convert_cli(tmp_path / "v.mp4", tmp_path / "a.csv", tmp_path / "ds", "--size", "16")
    assert r.returncode == 0, r.stderr
    r = _convert_cli(tmp_path / "nope.mp4", tmp_path / "a.csv", tmp_path / "ds2")
    assert r.returncode == 2 and "not found" in r.stderr


def test_same_index_needs_overwrite(tmp_path):
    """A second recording for episode 0 is refused (files unchanged) unless ``overwrite``;
    the dataset's files are readable by the group (0644)."""
    _video(tmp_path / "v.mp4", n=5)
    (tmp_path / "a.csv").write_text(CSV)
    args = (str(tmp_path / "v.mp4"), str(tmp_path / "a.csv"), str(tmp_path / "ds"))
    first = videos.convert(*args, size=16)
    ep = tmp_path / "ds" / "episodes" / "ep_00000.npz"
    before = ep.read_bytes(), (tmp_path / "ds" / "manifest.json").read_bytes()
    with pytest.raises(UserError, match="already holds episode 0: .*--overwrite"):
        videos.convert(*args, size=16)
    with pytest.raises(UserError, match="--size 16"):
        videos.convert(*args, index=1, size=8)
    assert (ep.read_bytes(), (tmp_path / "ds" / "manifest.json").read_bytes()) == before
    _video(tmp_path / "v.mp4", n=7)
    second = videos.convert(*args, size=16, overwrite=True)
    assert second["sha256"] != first["sha256"]
    for path in (ep, tmp_path / "ds" / "manifest.json"):
        assert path.stat().st_mode & 0o777 == 0o644, path

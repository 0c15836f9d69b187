"""A damaged latest checkpoint: reported by name, the newest intact one is restored.

Compared: the state restored after truncating every file of the latest checkpoint
(step 4) against the state saved at step 2, array by array; the damaged step is
moved to ``checkpoints-damaged/`` so that training can save step 4 again.
"""

import os

import numpy as np
import pytest

from common.errors import UserError
from training import checkpoint as ckpt


def _state(step):
    return {"w": np.full((3, 2), float(step), np.float32), "step": np.asarray(step, np.int32)}


def _truncate_all(folder):
    for d, _, names in os.walk(folder):
        for n in names:
            with open(os.path.join(d, n), "r+b") as f:
                f.truncate(max(0, os.path.getsize(f.name) // 3))


def test_truncated_latest_checkpoint_falls_back(tmp_path, capsys):
    wd = str(tmp_path)
    mgr = ckpt.manager(wd, every=1, keep=5)
    for step in (2, 4):
        ckpt.save(mgr, step, _state(step))
    _truncate_all(os.path.join(wd, "checkpoints", "4"))
    mgr = ckpt.manager(wd, every=1, keep=5)
    got = ckpt.restore(mgr, _state(0), set_aside=True)
    np.testing.assert_array_equal(got["w"], _state(2)["w"])
    assert int(got["step"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and os.path.join("checkpoints", "4") in err[0], err
    assert os.path.join("checkpoints-damaged", "4") in err[1], err
    assert sorted(os.listdir(os.path.join(wd, "checkpoints-damaged"))) == ["4"]
    assert ckpt.save(mgr, 4, _state(4), force=True)  # the step can be written again
    assert int(ckpt.restore(mgr, _state(0))["step"]) == 4


def test_no_intact_checkpoint_is_a_user_error(tmp_path):
    wd = str(tmp_path)
    mgr = ckpt.manager(wd, every=1, keep=5)
    ckpt.save(mgr, 1, _state(1))
    _truncate_all(os.path.join(wd, "checkpoints", "1"))
    with pytest.raises(UserError, match="no readable checkpoint"):
        ckpt.restore(ckpt.manager(wd, every=1, keep=5), _state(0), set_aside=True)
    assert os.listdir(os.path.join(wd, "checkpoints")) == ["1"]  # nothing moved

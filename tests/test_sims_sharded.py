"""Generation sharded over 4 (forced host) devices matches the single-device run.

Compared: episodes from a 4-device run (``XLA_FLAGS=--xla_force_host_platform_device_count=4``,
episodes split over a 1-D mesh) against the single-device run of the same config: identical
labels and grasp states, instrument and ring poses within one control tick of motion (8 mm;
XLA compiles a different batch size per device, so bitwise equality holds only for the same
device count: ``test_sims_dataset``). Episodes of 0.7 s: rounding differences grow
chaotically over longer ones (3 s: a ring 3 cm apart). The single-device run is the programs
of ``test_sims_dataset`` (2 scenes per call, 7-tick segments), so with the shared compilation
cache only the 4-device programs are compiled here.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from sims.env import PegRingEnv

# One worker, in order: later tests reuse the earlier ones' compiled rollouts (conftest.py).
pytestmark = pytest.mark.xdist_group("sim-data")


def _gen(out, devices):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    if devices > 1:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "jspartan.cli",
            "generate",
            "--config",
            "configs/spartan.py:tiny",
            "--set",
            "sim.episode_s_max=0.7",
            "--episodes",
            "4",
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
        cwd=os.path.dirname(os.path.dirname(__file__)),
    )
    assert r.returncode == 0, r.stderr[-2000:]


def test_sharded_generation_matches_single_device(tmp_path):
    env = PegRingEnv()
    tick = env.v_max * env.ctrl_dt  # a tip's or held ring's largest move in one control tick
    _gen(tmp_path / "one", 1)
    _gen(tmp_path / "four", 4)
    for i in range(4):
        name = f"episodes/ep_{i:05d}.npz"
        with np.load(tmp_path / "one" / name) as a, np.load(tmp_path / "four" / name) as b:
            assert sorted(a.files) == sorted(b.files)
            for k in ("phase", "verb", "target", "held", "mode", "user"):
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{name}:{k}")
            # A different float summation order (one device or four) moves rings by
            # rounding through their contacts; the hands reach for the rings where they lie,
            # so an operator decision (a grasp closing, a lift starting) can fall one control
            # tick apart, in which a tip or a held ring moves at most v_max x ctrl_dt.
            for k, tol in (("tip", tick), ("grip", 1e-5), ("ring_pos", tick)):
                np.testing.assert_allclose(a[k], b[k], atol=tol, err_msg=f"{name}:{k}")

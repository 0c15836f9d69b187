"""Generation sharded over 4 (forced host) devices writes the same files as one device.

Compared: episode bytes from a 4-device run (``XLA_FLAGS=--xla_force_host_platform_device_count=4``,
episodes split over a 1-D mesh) against the single-device run of the same config.
"""

import os
import subprocess
import sys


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
            "sim.episode_s_max=1.0",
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
    _gen(tmp_path / "one", 1)
    _gen(tmp_path / "four", 4)
    for i in range(4):
        name = f"episodes/ep_{i:05d}.npz"
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "four" / name).read_bytes(), (
            name
        )

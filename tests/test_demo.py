"""CI smoke test of the README's first command: ``jspartan demo --quick`` writes its report."""

import os
import subprocess
import sys

import pytest

# One worker, in order: later tests reuse the earlier ones' compiled rollouts (conftest.py).
pytestmark = pytest.mark.xdist_group("sim-data")


def test_demo_quick(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    r = subprocess.run(
        [sys.executable, "-m", "jspartan.cli", "demo", "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=1500,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    report = (out / "report.md").read_text()
    assert "SPARTAN dataset" in report
    for name in ("contact_sheet.png", "episode0.mp4"):
        assert (out / name).stat().st_size > 1000, name


def test_gl_default_only_where_egl_exists(monkeypatch):
    """MUJOCO_GL defaults to egl only when libEGL is found (with egl set and no libEGL,
    ``import mujoco`` fails and every command with it); a value the user set is kept."""
    import ctypes.util

    from jspartan import cli

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    cli._default_gl()
    assert "MUJOCO_GL" not in os.environ
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: f"lib{name}.so.1")
    cli._default_gl()
    assert os.environ["MUJOCO_GL"] == "egl"
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    cli._default_gl()
    assert os.environ["MUJOCO_GL"] == "osmesa"


def test_bad_cache_threshold_is_one_clear_line(monkeypatch, capsys, tmp_path):
    from jspartan import cli

    monkeypatch.setenv("JSPARTAN_CACHE_MIN_COMPILE_S", "soon")
    monkeypatch.setenv("JSPARTAN_CACHE_DIR", str(tmp_path / "cache"))
    assert cli.main(["stats", "no-such-dir"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "JSPARTAN_CACHE_MIN_COMPILE_S='soon'" in err[0], err
    assert not (tmp_path / "cache").exists()  # refused before anything is created

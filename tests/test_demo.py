"""CI smoke test of the README's first command: ``jspartan demo --quick`` writes its report."""

import os
import subprocess
import sys

import pytest

# One worker, in order: later tests reuse the earlier ones' compiled rollouts (conftest.py).
pytestmark = pytest.mark.xdist_group("sim-data")


def test_demo_quick(tmp_path):
    """The report has its three sections in order (shipped network on the shipped evaluation
    set, shipped closed loop with the safety-distance verdict, train-your-own) with their
    figures, and the run prints no RuntimeWarning (JAX's warning of a fork after its threads
    started, from a subprocess launched with a Python-level fork, was one)."""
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
    assert "RuntimeWarning" not in r.stderr + r.stdout, r.stderr[-3000:]
    report = (out / "report.md").read_text()
    heads = [
        "## 1. Shipped models on default-distribution episodes",
        "## 2. Shipped closed loop",
        "## 3. Train your own (a small example, not the shipped models)",
    ]
    pos = [report.find(h) for h in heads]
    assert -1 not in pos and pos == sorted(pos), pos
    shipped = report[pos[0] : pos[1]]
    for k in ("| phase_accuracy |", "| phase_edit_smoothed |", "| mAP_ivt |", "paper"):
        assert k in shipped, k
    loop = report[pos[1] : pos[2]]
    assert "| min_distance (mm) |" in loop and "Safety distance:" in loop
    assert "| below_d_s_ticks |" in loop and "| distance_violations |" not in loop
    assert "| phase_accuracy |" in report[pos[2] :]
    for name in ("contact_sheet.png", "episode0.mp4", "closed-loop/fig8.png"):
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

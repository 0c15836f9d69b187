"""CI smoke test of the README's first command: ``jspartan demo --quick`` writes its report."""

import os
import subprocess
import sys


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

"""``tools/gpu_full_run.py``: argument handling, the driver's bookkeeping and the packing,
on a stand-in results folder (no benchmark or training runs here).

Compared against: the packing limits the tool promises (at most 8 files of at most 16 MiB),
the archive members it lists, and the driver's recorded exit statuses of stand-in commands.
"""

import importlib.util
import json
import os
import sys
import tarfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location(
        "gpu_full_run", os.path.join(ROOT, "tools", "gpu_full_run.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_results(res):
    full, bench = res / "full", res / "bench"
    for d in (full / "plots", full / "stages", full / "weights", bench / "parts"):
        d.mkdir(parents=True)
    (full / "results.json").write_text(json.dumps({"spartan": {"unified": {"acc": 0.9}}}))
    (full / "tables.md").write_text("| a |\n")
    (full / "run.json").write_text('{"scale": "full"}')
    (full / "plots" / "fig.png").write_bytes(b"\x89PNG" + bytes(100))
    (full / "stages" / "data_spartan.json").write_text(json.dumps({"seconds": 120.5}))
    (full / "weights" / "net.safetensors").write_bytes(bytes(1000))
    (bench / "bench.json").write_text("{}")
    (bench / "bench.md").write_text("# bench\n")
    ship = res / "ship"
    (ship / "weights").mkdir(parents=True)
    (ship / "results.json").write_text(json.dumps({"ship": {"spartan_test": {"acc": 0.9}}}))
    (ship / "weights" / "spartan.safetensors").write_bytes(bytes(1000))
    (bench / "parts" / "mpc.json").write_text("{}")
    (res / "bench.log").write_text("bench line\n")
    (res / "full.log").write_text("stage data_spartan done\n")


def test_pack_keeps_to_the_limits_and_says_what_it_left_out(tool, tmp_path, capsys):
    res, dest = tmp_path / "res", tmp_path / "out"
    _fake_results(res)
    assert tool.main(["pack", "--res", str(res), "--dest", str(dest)]) == 0
    names = sorted(os.listdir(dest))
    assert names == sorted(
        [
            "results.json",
            "tables.md",
            "full.tar.gz",
            "ship.tar.gz",
            "bench.json",
            "bench.md",
            "logs.tar.gz",
            "pack.json",
        ]
    )
    assert len(names) <= 8 and all(os.path.getsize(dest / n) <= 16 * 2**20 for n in names)
    with tarfile.open(dest / "full.tar.gz") as t:
        got = set(t.getnames())
    assert {"plots/fig.png", "stages/data_spartan.json", "run.json"} <= got
    assert not any(n.startswith("weights") for n in got)
    with tarfile.open(dest / "ship.tar.gz") as t:  # the shipped networks come back whole
        assert set(t.getnames()) == {"results.json", "weights/spartan.safetensors"}
    with tarfile.open(dest / "logs.tar.gz") as t:
        assert set(t.getnames()) == {"bench.log", "full.log"}
    manifest = json.loads((dest / "pack.json").read_text())
    assert any("weights" in x for x in manifest["left_out"]) and manifest["missing"] == []


def test_pack_leaves_out_a_file_past_the_cap_and_names_what_is_missing(tool, tmp_path, monkeypatch):
    res, dest = tmp_path / "res", tmp_path / "out"
    _fake_results(res)
    (res / "bench" / "bench.md").unlink()
    monkeypatch.setattr(tool, "MAX_BYTES", 50)
    assert tool.main(["pack", "--res", str(res), "--dest", str(dest)]) == 0
    manifest = json.loads((dest / "pack.json").read_text())
    assert "bench/bench.md" in manifest["missing"]
    assert any(x.startswith("full.tar.gz") for x in manifest["left_out"])
    assert not (dest / "full.tar.gz").exists()


def test_drive_runs_the_phases_in_order_and_records_their_status(
    tool, tmp_path, monkeypatch, capsys
):
    res = tmp_path / "res"
    res.mkdir()
    order = res / "order.txt"
    py = [sys.executable, "-c"]
    mem = "import os; os.environ['XLA_PYTHON_CLIENT_MEM_FRACTION']"
    fake = {
        "bench": [[py + [f"open({str(order)!r}, 'a').write('bench ')"]]],
        "full": [
            # a step's commands run at once, each with a share of the card's memory
            [py + [f"{mem}; import time; time.sleep(0.5); open({str(order)!r}, 'a').write('a ')"],
             py + [f"{mem}; open({str(order)!r}, 'a').write('b ')"]],
            [py + ["import sys; print('boom'); sys.exit(3)"]],
            [py + [f"open({str(order)!r}, 'a').write('never ')"]],
        ],
    }  # fmt: skip
    monkeypatch.setattr(tool, "commands", lambda r: fake)
    assert tool.main(["drive", "--res", str(res), "--site", str(tmp_path / "site")]) == 1
    st = json.loads((res / "status.json").read_text())
    assert st["phase"] == "failed"
    assert st["phases"]["bench"]["rc"] == 0 and st["phases"]["full"]["rc"] == 3
    assert order.read_text() == "bench b a "  # the pair at once, nothing after a failed step
    assert "boom" in (res / "full.log").read_text()
    stages = res / "full" / "stages"
    stages.mkdir(parents=True)
    (stages / "data_saras.json").write_text(json.dumps({"seconds": 60.0}))
    assert tool.main(["status", "--res", str(res)]) == 0
    out = capsys.readouterr().out
    assert "phase failed" in out and "full: rc 3" in out and "data_saras: 60 s" in out


def test_bad_arguments_and_a_running_driver_are_refused(tool, tmp_path, capsys):
    res = tmp_path / "res"
    assert tool.main(["start", "--res", str(res), "--phases", "bench,gpu"]) == 2
    assert "--phases" in capsys.readouterr().err
    assert tool.main(["status", "--res", str(res)]) == 2
    assert "no run" in capsys.readouterr().err
    res.mkdir(exist_ok=True)
    (res / "status.json").write_text(json.dumps({"phase": "full", "driver_pid": os.getpid()}))
    assert tool.main(["start", "--res", str(res), "--skip-install"]) == 2
    assert "still going" in capsys.readouterr().err


def test_status_repeats_until_the_run_ends_or_the_time_is_up(tool, tmp_path, capsys):
    res = tmp_path / "res"
    res.mkdir()
    (res / "status.json").write_text(json.dumps({"phase": "full", "driver_pid": None}))
    assert tool.main(["status", "--res", str(res), "--every", "0.01", "--for", "0.1"]) == 0
    assert capsys.readouterr().out.count("phase full") >= 2
    (res / "status.json").write_text(json.dumps({"phase": "done", "driver_pid": None}))
    assert tool.main(["status", "--res", str(res), "--every", "5", "--for", "60"]) == 0
    assert capsys.readouterr().out.count("phase done") == 1

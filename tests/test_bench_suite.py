"""``jspartan bench all``: one JSON and one table, resumable per benchmark.

The suite's bookkeeping runs on a stand-in runner (no benchmark is timed); one real
``bench all --quick`` of the cheapest benchmark checks the subprocess path end to end.
"""

import json
import os

import pytest

from common.errors import UserError
from jspartan import cli
from jspartan.bench import suite


def _fake(calls, fail=()):
    def runner(name, argv, log_path):
        calls.append(name)
        if name in fail:
            return None, "exit 1: RuntimeError: out of memory"
        return {"bench": name, "speed": 2.5, "nested": {"a": 1}, "rows": [{"x": 0.5}]}, ""

    return runner


def test_every_target_has_quick_args():
    assert set(suite.BENCHMARKS) == set(suite.QUICK_ARGS) == set(cli.BENCHES) - {"all"}


def test_suite_writes_one_json_and_one_table_and_resumes(tmp_path):
    out, calls = str(tmp_path / "b"), []
    logs = []
    s = suite.run_suite(out, list(suite.BENCHMARKS), True, runner=_fake(calls, fail={"train"}),
                        log=logs.append)  # fmt: skip
    assert calls == list(suite.BENCHMARKS)
    assert set(s["failed"]) == {"train"} and "train" not in s["benchmarks"]
    with open(os.path.join(out, "bench.json")) as f:
        summary = json.load(f)
    assert summary["quick"] and summary["machine"]["versions"]["jax"]
    assert summary["benchmarks"]["mpc"]["result"]["speed"] == 2.5
    assert summary["benchmarks"]["mpc"]["argv"] == ["--json", *suite.QUICK_ARGS["mpc"]]
    with open(os.path.join(out, "bench.md")) as f:
        md = f.read()
    assert "| mpc | speed | 2.5 |" in md and "| sim | nested.a | 1 |" in md
    assert "| loop | rows[0].x | 0.5 |" in md and "- train: not measured" in md
    # Re-running runs only what did not finish; --redo runs a finished one again.
    calls.clear()
    s = suite.run_suite(out, list(suite.BENCHMARKS), True, runner=_fake(calls), log=logs.append)
    assert calls == ["train"] and not s["failed"]
    calls.clear()
    suite.run_suite(out, ["mpc"], True, redo=["mpc"], runner=_fake(calls), log=logs.append)
    assert calls == ["mpc"]
    # A full run does not mix with quick parts in one folder.
    with pytest.raises(UserError, match="--redo mpc"):
        suite.run_suite(out, ["mpc"], False, runner=_fake(calls), log=logs.append)


def test_bad_names_exit_2(tmp_path, capsys):
    assert cli.main(["bench", "all", "--out", str(tmp_path / "x"), "--only", "gpu"]) == 2
    assert "gpu" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "x")


def test_bench_all_quick_runs_a_real_benchmark(tmp_path, capsys):
    out = str(tmp_path / "q")
    assert cli.main(["bench", "all", "--quick", "--only", "metrics", "--out", out]) == 0
    with open(os.path.join(out, "bench.json")) as f:
        summary = json.load(f)
    res = summary["benchmarks"]["metrics"]["result"]
    assert res["bench"] == "metrics" and res["results"][0]["total_s"] > 0
    part = os.path.join(out, "parts", "metrics.json")
    mtime = os.path.getmtime(part)
    assert cli.main(["bench", "all", "--quick", "--only", "metrics", "--out", out]) == 0
    assert os.path.getmtime(part) == mtime  # resumed: not run again
    assert "finished before" in capsys.readouterr().out

"""`jspartan bench model` through the CLI: JSON shape and the UserError path."""

import json

from jspartan.cli import main


def test_bench_model_quick_json(capsys):
    rc = main(
        [
            "bench",
            "model",
            "--quick",
            "--json",
            "--iters",
            "2",
            "--skip",
            "backbone,train,saras_streaming",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["quick"] and out["streaming"]["backbone"] == "tiny"
    assert 0 < out["streaming"]["min_ms"] <= out["streaming"]["median_ms"]
    assert "backbone" not in out and "train" not in out


def test_bench_model_bad_skip_exits_2(capsys):
    assert main(["bench", "model", "--quick", "--skip", "gpu"]) == 2
    assert "--skip" in capsys.readouterr().err

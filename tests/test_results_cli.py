"""``jspartan results --scale tiny``: end to end, SIGKILL mid-way, rerun, same metrics.

* An uninterrupted run writes ``results.json`` with every required key
  (``spartan.<row>.<metric>``, ``saras.<row>.<metric>``,
  ``closed_loop.<row>.<metric>``, ``stages_s``, ``commit``, ``machine``),
  ``tables.md`` and the plots.
* The SPARTAN task alone again (``--tasks spartan``) in a copy of that run whose
  unified-network stage is undone: the finished stages are skipped (their progress lines
  say so); the unified network, SIGKILLed once it has saved a checkpoint and started
  again, resumes from it and the run ends with the uninterrupted run's SPARTAN metrics.
* ``--scale ship`` (with the tiny configs) on the datasets of that run.
* Bad input: an --out that exists and is not a results directory, or that holds
  a run of another scale, unknown --tasks or a --data that is not a dataset, is
  one line on stderr, exit status 2, nothing written.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from jspartan import cli
from training import results_cli as RC

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SECTIONS = ("spartan", "saras", "closed_loop")
VOLATILE = ("wall_s",)


def _cmd(out, *extra):
    return [
        sys.executable,
        "-m",
        "jspartan.cli",
        "results",
        "--scale",
        "tiny",
        "--out",
        out,
        *extra,
    ]


def _env():
    return dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT)


def _metrics(path):
    with open(os.path.join(path, "results.json")) as f:
        r = json.load(f)
    return {s: _drop(r[s]) for s in SECTIONS}, r


def _has_checkpoint(workdir):
    folder = os.path.join(workdir, "checkpoints")
    return os.path.isdir(folder) and any(n.isdigit() for n in os.listdir(folder))


def _drop(x):
    if isinstance(x, dict):
        return {k: _drop(v) for k, v in x.items() if k not in VOLATILE}
    return x


# One worker runs the module: the reference run (a module fixture) is made once and read by
# the resume test and the ship-scale test.
pytestmark = pytest.mark.xdist_group("results")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted ``jspartan results --scale tiny`` run of every task."""
    ref = str(tmp_path_factory.mktemp("results") / "ref")
    p = subprocess.run(
        _cmd(ref), cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=2400
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return ref


@pytest.mark.slow
def test_tiny_run_writes_every_result(reference):
    ref = reference
    _, full = _metrics(ref)
    for row in ("prior", "frame_only", "unified"):
        for k in ("phase_accuracy", "inMAE", "oMAE", "wMAE", "mAP_v", "mAP_t", "mAP_vt", "mAP_ivt"):
            assert k in full["spartan"][row]
        assert 0.0 <= full["spartan"][row]["phase_accuracy"] <= 1.0
    for row in ("kClass", "ResNet", "sResNet", "skResNet", "EdSkResNet"):
        for k in ("accuracy", "edit", "F1@10", "F1@25", "F1@50"):
            assert k in full["saras"][row]
        assert 0.0 <= full["saras"][row]["accuracy"] <= 1.0
    assert {"EdSkResNet+0.5s", "EdSkResNet+1s"} <= set(full["saras"])
    for row in ("model", "oracle", "noisy"):
        for k in ("success_rate", "velocity_violations", "distance_violations_feasible"):
            assert k in full["closed_loop"][row]
    assert full["commit"]["sha"] and full["machine"]["cores"]
    assert set(full["stages_s"]) >= {"data_spartan", "spartan_spartan_s0", "saras_edsk", "report"}
    assert os.path.exists(os.path.join(ref, "tables.md"))
    plots = os.listdir(os.path.join(ref, "plots"))
    assert any("phase_ribbons" in n for n in plots) and "saras_confusion.png" in plots
    assert "closed_loop_model_fig8.png" in plots
    assert os.path.exists(os.path.join(ref, "weights", "spartan.safetensors"))


@pytest.mark.slow
def test_tiny_run_resumes_after_sigkill_with_the_same_metrics(reference, tmp_path):
    """The SPARTAN task of the reference run again (``--tasks spartan``) in a copy of it
    whose unified-network stage has not run: the finished stages are skipped, and the
    unified network, SIGKILLed once it has saved a checkpoint and then started again,
    resumes and ends with the reference's SPARTAN metrics."""
    want, _ = _metrics(reference)
    out = str(tmp_path / "killed")
    shutil.copytree(reference, out)
    os.remove(os.path.join(out, "results.json"))
    os.remove(os.path.join(out, "stages", "spartan_spartan_s0.json"))
    wd = os.path.join(out, "spartan", "runs", "spartan_s0")
    shutil.rmtree(wd)
    only = ("--tasks", "spartan")
    proc = subprocess.Popen(
        _cmd(out, *only), cwd=ROOT, env=_env(), stdout=subprocess.PIPE, text=True
    )
    t0 = time.time()
    while not _has_checkpoint(wd) and proc.poll() is None and time.time() - t0 < 1200:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not os.path.exists(os.path.join(out, "stages", "spartan_spartan_s0.json"))
    assert not os.path.exists(os.path.join(out, "results.json"))
    p = subprocess.run(
        _cmd(out, *only), cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=2400
    )
    assert p.returncode == 0, p.stderr[-3000:]
    for stage in ("data_spartan", "spartan_prior_s0", "spartan_frame_only_s0", "spartan_users_s0"):
        assert any(stage in ln and "skipped" in ln for ln in p.stdout.splitlines()), p.stdout
    assert any("spartan_spartan_s0" in ln and "done" in ln for ln in p.stdout.splitlines()), (
        p.stdout
    )
    with open(os.path.join(out, "stages", "spartan_spartan_s0.json")) as f:
        assert json.load(f)["result"]["train"]["resumed_from"] > 0
    with open(os.path.join(out, "results.json")) as f:
        got = _drop(json.load(f)["spartan"])
    assert got == want["spartan"]


def test_bad_out_is_one_line_exit_2_and_nothing_written(tmp_path, capsys):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    assert cli.main(["results", "--scale", "tiny", "--out", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert "not a `jspartan results` directory" in err and len(err.splitlines()) == 1
    assert os.listdir(other) == ["keep.txt"]
    afile = tmp_path / "file"
    afile.write_text("x")
    assert cli.main(["results", "--scale", "tiny", "--out", str(afile)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert afile.read_text() == "x"
    prev = tmp_path / "prev"
    prev.mkdir()
    (prev / RC.RUN_FILE).write_text(json.dumps({"scale": "cpu"}))
    assert cli.main(["results", "--scale", "tiny", "--out", str(prev)]) == 2
    assert "--scale cpu run" in capsys.readouterr().err
    assert sorted(os.listdir(prev)) == [RC.RUN_FILE]
    assert (
        cli.main(["results", "--scale", "tiny", "--tasks", "nope", "--out", str(tmp_path / "n")])
        == 2
    )
    assert "unknown --tasks" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "n")
    args = ["results", "--scale", "tiny", "--data", str(other), "--out", str(tmp_path / "d")]
    assert cli.main(args) == 2
    assert "no dataset at" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "d")


@pytest.mark.slow
def test_ship_scale_trains_both_shipped_models_and_writes_loadable_files(
    reference, tmp_path, monkeypatch
):
    """``--scale ship`` with the tiny configs in place of its own (the same stages and
    code), on the reference run's SPARTAN and SARAS datasets (the same configs: its data
    stages find them complete): it runs only the stages of the two shipped networks, and ``OUT/weights`` holds
    float16-stored files that load and rebuild their networks, the unified network's phase
    filter (fitted on its training split) and the evaluation set of its test split, which
    ``jspartan eval`` without a workdir scores."""
    import dataclasses

    import numpy as np

    from jspartan import weights as JW
    from jspartan.data import evalset
    from jspartan.models.phase_filter import PhaseFilter
    from training import evaluate as E

    tiny = RC.SCALES["tiny"]
    ship = dataclasses.replace(
        RC.SCALES["ship"], spartan=tiny.spartan, saras=tiny.saras, spartan_set=tiny.spartan_set
    )
    monkeypatch.setitem(RC.SCALES, "ship", ship)
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    configs = RC._configs

    def on_reference_data(scale, out):
        sp, sa = configs(scale, out)
        sa.train.dataset = os.path.join(reference, "saras", "data")
        return sp, sa

    monkeypatch.setattr(RC, "_configs", on_reference_data)
    out = str(tmp_path / "ship")
    res = RC.run_all("ship", out, quiet=True, data=os.path.join(reference, "spartan", "data"))
    assert set(res["stages_s"]) == {
        "data_spartan", "data_saras", "frame_cache", "spartan_spartan_s0", "saras_edsk",
        "weights", "report",
    }  # fmt: skip
    assert set(res["saras"]) == {"skResNet", "EdSkResNet"}
    assert 0.0 <= res["ship"]["spartan_test"]["phase_accuracy"] <= 1.0
    assert "phase_edit_smoothed" in res["spartan"]["unified"]
    dest = os.path.join(out, "weights")
    sp = JW.load(os.path.join(dest, "spartan.safetensors"))
    ed = JW.load(os.path.join(dest, "edskresnet.safetensors"))
    assert sp.kind == "spartan" and ed.kind == "edskresnet"
    assert sp.config.variant == "tiny" and sp.info["step"] > 0
    pf = PhaseFilter.from_dict(sp.info["phase_filter"])
    assert pf.num_phases == sp.config.model.num_phases
    es = evalset.read(os.path.join(dest, "spartan_eval.npz"))
    assert es["meta"]["episodes"] == sp.info["eval_set"]["episodes"] and es["episodes"]
    with open(os.path.join(out, "spartan", "runs", "spartan_s0", "eval.json")) as f:
        assert json.load(f)["phase_filter"] == sp.info["phase_filter"]
    from safetensors import safe_open

    with safe_open(os.path.join(dest, "spartan.safetensors"), framework="numpy") as f:
        dtypes = {f.get_tensor(k).dtype for k in f.keys()}
    assert np.dtype(np.float16) in dtypes and np.dtype(np.float32) not in dtypes
    monkeypatch.setattr(JW, "shipped_path", lambda kind: os.path.join(dest, f"{kind}.safetensors"))
    monkeypatch.setattr(JW, "shipped_eval_path", lambda: os.path.join(dest, "spartan_eval.npz"))
    got = E.evaluate_shipped(None)
    assert got["phase_accuracy"] == res["ship"]["spartan_test"]["phase_accuracy"]

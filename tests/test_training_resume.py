"""Crash safety and data parallelism, each run in its own process (tiny config, CPU).

* A run SIGKILLed after step 3 (checkpoint at step 2) and resumed ends with
  bit-identical parameters and the same CSV log as an uninterrupted run; so does
  a finished run whose latest checkpoint (step 6) was truncated, resumed from
  step 4 (the damaged checkpoint named and set aside).
* The same steps with the batch sharded over 4 host devices
  (``--xla_force_host_platform_device_count=4``) give the 1-device losses and
  gradient norms to float tolerance (only the reduction order differs).
* ``jspartan train`` then ``jspartan eval --json`` report the same metrics
  (eval.json written at the end of training is the reference), and a workdir
  of another config is refused with exit status 2.

The processes share a persistent compilation cache, so the identical
programs compile once.
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest

from training.synthetic import write_synthetic_dataset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = """
import json, sys
import jax, numpy as np
from jspartan.config import load_config
from training import spartan as T
cfg = load_config("configs/spartan.py:tiny", sys.argv[3:])
out = T.train(cfg, sys.argv[1], sys.argv[2], progress=False)
leaves = jax.tree_util.tree_leaves(out["state"].params)
np.savez(sys.argv[1] + "/params.npz", *[np.asarray(x) for x in leaves])
print("INFO" + json.dumps(out["info"]))
"""
FAST_COMPILE = "--xla_backend_optimization_level=0"
BASE = [
    "train.renderer=splat",
    "train.keep_checkpoints=10",
    "train.stage1_epochs=2",
    "train.stage2_epochs=2",
]  # 2 steps per epoch here: stage 2 starts at step 4


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    write_synthetic_dataset(str(root / "data"), n_episodes=4, n_frames=60, users=2)
    e = dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        JAX_COMPILATION_CACHE_DIR=str(root / "cache"),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="-1",
    )
    # These runs are a few steps each, so their compiles are nearly all of their time: LLVM at
    # -O0 cuts one cold training run 55 -> 37 s on a 2-core box (docs/bench/tests.md). Every run
    # here uses the same flags, so the bit-identity checks compare like with like.
    e["XLA_FLAGS"] = FAST_COMPILE
    return root, e


def _train(root, env, name, overrides=(), extra_env=None):
    wd = str(root / name)
    p = subprocess.run(
        [sys.executable, "-c", SCRIPT, wd, str(root / "data"), *BASE, *overrides],
        cwd=ROOT,
        env=dict(env, **(extra_env or {})),
        capture_output=True,
        text=True,
        timeout=600,
    )
    info = None
    for line in p.stdout.splitlines():
        if line.startswith("INFO"):
            info = json.loads(line[4:])
    return p, wd, info


def _params(wd):
    with np.load(os.path.join(wd, "params.npz")) as z:
        return [z[k] for k in sorted(z.files, key=lambda s: int(s.split("_")[1]))]


def _csv(wd):
    with open(os.path.join(wd, "metrics.csv")) as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_sigkill_resume_sharding_and_cli(env, capsys):
    root, e = env
    p, full, info = _train(root, e, "full")
    assert p.returncode == 0, p.stderr[-3000:]
    assert info["steps"] == 6 and info["resumed_from"] == 0

    p, killed, _ = _train(root, e, "killed", extra_env={"JSPARTAN_FAULT_KILL_AT_STEP": "3"})
    assert p.returncode == -signal.SIGKILL, p.stderr[-3000:]
    assert sorted(os.listdir(os.path.join(killed, "checkpoints"))) == ["2"]
    assert max(int(r["step"]) for r in _csv(killed)) == 3  # logged past the checkpoint
    p, _, info = _train(root, e, "killed")
    assert p.returncode == 0, p.stderr[-3000:]
    assert info["resumed_from"] == 2
    a, b = _params(full), _params(killed)
    assert len(a) == len(b) > 10
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert _csv(full) == _csv(killed)

    # A damaged latest checkpoint (every file of step 6 truncated): named on stderr, set
    # aside, and the run resumes from step 4 to the same parameters.
    damaged = str(root / "damaged")
    shutil.copytree(full, damaged)
    os.remove(os.path.join(damaged, "params.npz"))
    for d, _, names in os.walk(os.path.join(damaged, "checkpoints", "6")):
        for n in names:
            os.truncate(os.path.join(d, n), os.path.getsize(os.path.join(d, n)) // 3)
    p, _, info = _train(root, e, "damaged")
    assert p.returncode == 0, p.stderr[-3000:]
    assert info["resumed_from"] == 4
    assert os.path.join("checkpoints", "6") in p.stderr
    assert os.listdir(os.path.join(damaged, "checkpoints-damaged")) == ["6"]
    for x, y in zip(a, _params(damaged)):
        np.testing.assert_array_equal(x, y)

    # Data parallelism: the first 2 steps on 4 devices vs 1 device (the full run's
    # steps 1-2 draw the same batches). Loss and gradient norm are compared, not
    # parameters: Adam's first steps are +-lr * sign(g), which rounding can flip.
    p, four, info4 = _train(
        root,
        e,
        "four",
        ["train.max_steps=2"],
        {"XLA_FLAGS": FAST_COMPILE + " --xla_force_host_platform_device_count=4"},
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert info4["devices"] == 4
    for r1, r4 in zip(_csv(full)[:2], _csv(four)):
        assert r1["step"] == r4["step"]
        for k in ("loss", "loss_phase", "loss_ant", "loss_verb", "grad_norm", "phase_acc"):
            assert float(r4[k]) == pytest.approx(float(r1[k]), rel=1e-4, abs=1e-6), k
    for x, y in zip(_params(four), a):
        assert x.shape == y.shape

    # CLI: train (resumes the finished 2-step run: no steps) + eval, then refusal.
    cli = [sys.executable, "-m", "jspartan.cli"]
    sets = sum([["--set", s] for s in BASE + ["train.max_steps=2"]], [])
    data = str(root / "data")
    p = subprocess.run(
        cli
        + [
            "train",
            "--config",
            "configs/spartan.py:tiny",
            "--workdir",
            four,
            "--data",
            data,
            "--quiet",
            *sets,
        ],
        cwd=ROOT,
        env=e,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    with open(os.path.join(four, "eval.json")) as f:
        ref = json.load(f)
    assert ref["train"]["resumed_from"] == 2
    p = subprocess.run(
        cli + ["eval", "--workdir", four, "--json"],
        cwd=ROOT,
        env=e,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    got = json.loads(p.stdout.strip().splitlines()[-1])
    for k in (
        "phase_accuracy",
        "phase_jaccard",
        "ant_wMAE",
        "ant_inMAE",
        "ant_oMAE",
        "mAP_v",
        "mAP_t",
        "mAP_vt",
        "mAP_ivt",
        "mAP_ivt_global",
        "phase_edit",
    ):
        assert k in got and got[k] == pytest.approx(ref[k], rel=1e-6, abs=1e-9), k
    assert got["step"] == 2 and got["same_dataset_as_training"]
    p = subprocess.run(
        cli
        + [
            "train",
            "--config",
            "configs/spartan.py:tiny",
            "--workdir",
            four,
            "--data",
            data,
            "--quiet",
            *sets,
            "--set",
            "train.seed=7",
        ],
        cwd=ROOT,
        env=e,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 2 and "another config" in p.stderr
    assert len(p.stderr.strip().splitlines()[-1]) < 300

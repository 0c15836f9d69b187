"""Dataset generation: labels, determinism, resumption, manifest, stats and CLI errors.

Compared: two generations with the same seed are byte-identical; a resumed
run equals an uninterrupted one; labels are consistent with the vocabulary
and with the board state they are derived from (``sims.board_state``).
"""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from common.errors import UserError
from jspartan.config import load_config
from jspartan.data import dataset as D
from jspartan.data import labels as LB
from jspartan.data.generate import chunk_size, generate
from jspartan.data.stats import dataset_stats
from jspartan.files import atomic_write_bytes
from sims import board_state as B
from sims import vocab

# One worker, in order: later tests reuse the earlier ones' compiled rollouts (conftest.py).
pytestmark = pytest.mark.xdist_group("sim-data")


# The raw output of the fixture's one chunk (``make_chunk_runner``), for the kill test.
_CHUNKS = []


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from sims import spartan_task as T

    cfg = load_config("configs/spartan.py:tiny")
    out = str(tmp_path_factory.mktemp("ds") / "tiny")
    real = T.make_chunk_runner

    def recording(cfg):
        run = real(cfg)
        return lambda idx, progress=None: _CHUNKS.append(run(idx, progress)) or _CHUNKS[-1]

    T.make_chunk_runner = recording
    try:
        generate(cfg, out, progress=False)
    finally:
        T.make_chunk_runner = real
    return cfg, out


def test_manifest_and_episodes(tiny):
    cfg, out = tiny
    m = D.open_dataset(out)
    assert m["task"] == "spartan" and m["seed"] == cfg.seed
    assert m["versions"]["mujoco"] == "4.0.1"
    assert len(m["episodes"]) == cfg.episodes
    for e in m["episodes"]:
        assert D.sha256_file(os.path.join(out, e["file"])) == e["sha256"]
        ep = D.read_episode(out, e["index"])
        t = len(ep["phase"])
        assert t == e["frames"] == int(round(cfg.sim.episode_s_max * m["fps"]))
        assert ep["ring_pos"].shape == (t, 4, 3) and ep["tip"].shape == (t, 2, 4)
        assert ep["user"].shape == () and int(ep["user"]) == e["index"] % cfg.users


def test_labels_are_consistent(tiny):
    _, out = tiny
    for i in range(2):
        ep = D.read_episode(out, i)
        ph = ep["phase"].astype(int)
        assert ph[0] == 0 and np.all(np.diff(ph) >= 0) and np.all(np.diff(ph) <= 1)
        verb, target = ep["verb"].astype(int), ep["target"].astype(int)
        assert np.all((verb >= 0) & (verb <= vocab.NULL_VERB))
        assert np.all((target >= 0) & (target <= vocab.NULL_TARGET))
        assert np.all((verb == vocab.NULL_VERB) == (target == vocab.NULL_TARGET))
        tid = LB.triplet_ids(ep["verb"], ep["target"])
        active = verb != vocab.NULL_VERB
        assert np.all(tid[active] >= 0), "every active label is a vocabulary triplet"
        # The initial board matches no phase configuration (the phase-0 rule).
        cfgs = np.asarray(B.any_configuration(ep["ring_pos"][0]))
        assert not cfgs.any()


def test_same_seed_same_bytes_and_resume(tiny, tmp_path):
    cfg, out = tiny
    other = str(tmp_path / "again")
    # Simulate a run killed after episode 0: only episode 0 and a manifest listing it.
    os.makedirs(os.path.join(other, "episodes"))
    m = D.read_manifest(out)
    with open(os.path.join(out, m["episodes"][0]["file"]), "rb") as f:
        atomic_write_bytes(os.path.join(other, m["episodes"][0]["file"]), f.read())
    partial = dict(m, episodes=m["episodes"][:1])
    D.write_manifest(other, partial)
    # A half-written temporary file from the killed run must not matter.
    with open(os.path.join(other, "episodes", ".tmp-junk"), "wb") as f:
        f.write(b"partial")
    s = generate(cfg, other, progress=False)
    assert s["generated"] == 1 and s["skipped"] == 1
    for e in m["episodes"]:
        a = open(os.path.join(out, e["file"]), "rb").read()
        b = open(os.path.join(other, e["file"]), "rb").read()
        assert a == b
    # Re-running a finished dataset generates nothing.
    assert generate(cfg, other, progress=False)["generated"] == 0
    # A corrupted episode is detected by its checksum and regenerated.
    with open(os.path.join(other, m["episodes"][1]["file"]), "wb") as f:
        f.write(b"corrupt")
    assert generate(cfg, other, progress=False)["generated"] == 1


# A generation that SIGKILLs itself at one point (argv: point, out, chunk.npz). The chunk's
# simulation is replaced by its recorded output (the fixture's): it writes nothing, so the
# disk at a kill inside it is that of a kill inside the real one, without its compile.
_KILLED_RUN = """
import os, signal, sys
import numpy as np
import jspartan.data.generate as G
from jspartan.config import load_config
from jspartan.data import dataset as D
from sims import spartan_task as task

point, out, chunk = sys.argv[1:]
die = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
arrays = dict(np.load(chunk))  # episodes 0, 1
recorded = lambda idx, progress=None: {k: v[np.asarray(idx)] for k, v in arrays.items()}
task.make_chunk_runner = lambda cfg: recorded
if point == "chunk-start":
    task.make_chunk_runner = lambda cfg: die
elif point == "chunk-end":
    task.make_chunk_runner = lambda cfg: lambda idx, progress=None: die(recorded(idx))
elif point == "episode-rename":
    replace = os.replace
    os.replace = lambda a, b: die() if b.endswith("ep_00001.npz") else replace(a, b)
elif point == "manifest-update":
    write = D.write_manifest
    D.write_manifest = lambda root, m: die() if len(m["episodes"]) == 2 else write(root, m)
G.generate(load_config("configs/spartan.py:tiny"), out, progress=False)
"""


def _tree(root):
    out = {}
    for folder, _, names in os.walk(root):
        for n in names:
            path = os.path.join(folder, n)
            out[os.path.relpath(path, root)] = open(path, "rb").read()
    return out


def test_sigkill_anywhere_then_resume_is_byte_identical(tiny, tmp_path, monkeypatch):
    """A generation SIGKILLed at several points (entering and leaving the first chunk's
    simulation, while renaming an episode file, before the manifest lists the last episode),
    each time re-run on the same folder, ends with the same files and bytes as an
    uninterrupted run (the fixture's; no temporaries left)."""
    from sims import spartan_task as T

    cfg, ref = tiny
    out, chunk = str(tmp_path / "killed"), str(tmp_path / "chunk.npz")
    np.savez(chunk, **_CHUNKS[0])
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    for point in ("chunk-start", "chunk-end", "episode-rename", "manifest-update"):
        r = subprocess.run(
            [sys.executable, "-c", _KILLED_RUN, point, out, chunk], env=env, capture_output=True
        )
        assert r.returncode == -9, (point, r.stderr[-2000:])
        assert D.read_manifest(out) is not None, point  # a manifest from the start
        if point == "episode-rename":  # a half-done rename leaves a temporary behind
            assert any(n.startswith(".tmp-") for n in os.listdir(os.path.join(out, "episodes")))
    recorded = lambda idx, progress=None: {k: v[np.asarray(idx)] for k, v in _CHUNKS[0].items()}
    monkeypatch.setattr(T, "make_chunk_runner", lambda cfg: recorded)
    s = generate(cfg, out, progress=False)
    assert s["generated"] == 1 and s["skipped"] == 1
    assert _tree(out) == _tree(ref)


def test_chunk_depends_on_config_and_machine_only():
    """Batch shape per vmapped call (hand-worked): capped by the dataset's episodes, rounded
    up to the device count; a resumed run has no say in it (same shape, same bytes)."""
    cfg = load_config("configs/spartan.py", ["episodes=4"])
    assert chunk_size(cfg, "cpu", 1) == 4  # not padded to sim.chunk = 16
    assert chunk_size(cfg, "gpu", 1) == 4
    cfg = load_config("configs/spartan.py", [])
    assert chunk_size(cfg, "cpu", 1) == 16 and chunk_size(cfg, "gpu", 1) == 46
    assert chunk_size(cfg, "gpu", 4) == 48 and chunk_size(cfg, "cpu", 3) == 18


def test_refuses_dataset_of_another_config(tiny):
    _, out = tiny
    cfg2 = load_config("configs/spartan.py:tiny", ["seed=7"])
    before = {
        n: os.path.getmtime(os.path.join(out, "episodes", n))
        for n in os.listdir(os.path.join(out, "episodes"))
    }
    with pytest.raises(UserError, match="another config"):
        generate(cfg2, out, progress=False)
    after = {
        n: os.path.getmtime(os.path.join(out, "episodes", n))
        for n in os.listdir(os.path.join(out, "episodes"))
    }
    assert before == after


def test_refuses_to_resume_a_dataset_of_another_scene(tiny, tmp_path, monkeypatch):
    """A dataset stepped with an earlier sims/assets/spartan.xml is not completed with the
    current physics: one clear error, nothing written."""
    import shutil

    import jspartan.data.generate as G

    cfg, src = tiny
    out = str(tmp_path / "partial")
    shutil.copytree(src, out)
    eps = os.path.join(out, "episodes")
    os.remove(os.path.join(eps, sorted(os.listdir(eps))[0]))  # a run stopped half-way
    before = sorted(os.listdir(eps)), open(os.path.join(out, "manifest.json"), "rb").read()
    monkeypatch.setattr(G, "scene_checksum", lambda task: "0" * 64)
    with pytest.raises(UserError, match="another spartan scene"):
        generate(cfg, out, progress=False)
    assert (
        sorted(os.listdir(eps)),
        open(os.path.join(out, "manifest.json"), "rb").read(),
    ) == before


def test_stats(tiny):
    _, out = tiny
    s = dataset_stats(out)
    for key in (
        "episodes",
        "users",
        "frames",
        "duration_s_mean",
        "phase_durations_s",
        "phases_in_order",
        "distinct_triplets",
        "triplet_duration_s_p5",
        "triplet_duration_s_p95",
    ):
        assert key in s
    assert s["episodes"] == 2 and s["users"] == 2 and s["frames"] == 60
    assert s["phases_in_order"] is False  # 3-second episodes never leave phase 0
    # Seen and unseen triplets partition the vocabulary (names as in the shipped vocab file).
    names = {t["name"] for t in vocab.load()["triplets"]}
    assert s["triplets_possible"] == len(names) == 56
    assert set(s["triplets_unseen"]) <= names
    assert len(s["triplets_unseen"]) == s["triplets_possible"] - s["distinct_triplets"]
    for key in (
        "cond_entropy_bits",
        "top1_coverage",
        "phase_jaccard",
        "joint_states",
        "both_active_frac",
    ):
        assert key in s["complexity"]


def _cli(*args, cwd=None):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    return subprocess.run(
        [sys.executable, "-m", "jspartan.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
    )


@pytest.mark.parametrize(
    "args, msg",
    [
        (["generate", "--task", "juggling", "--out", "X"], "unknown task"),
        (["generate", "--episodes", "0", "--out", "X"], "argument --episodes: must be >= 1"),
        (["generate", "--users", "-3", "--out", "X"], "argument --users: must be >= 1"),
        (
            ["generate", "--config", "spartan:huge", "--out", "X"],
            "unknown spartan config variant",
        ),
        (["generate", "--set", "sim.teleport=1", "--out", "X"], "unknown config key"),
        (["generate", "--set", "sim.ls_iterations=0", "--out", "X"], "sim.ls_iterations=0: must"),
        (["stats", "/nonexistent/dir"], "no dataset"),
    ],
)
def test_cli_bad_input(args, msg, tmp_path):
    r = _cli(*args, cwd=tmp_path)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if "warp" not in ln]
    assert len(lines) == 1 and msg in lines[0], r.stderr
    assert not os.path.exists(tmp_path / "X")


def test_cli_stats_json(tiny):
    _, out = tiny
    r = _cli("stats", out, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["episodes"] == 2


def test_segmented_chunk_equals_one_rollout(tiny, monkeypatch):
    """Compared: a chunk run in 7-tick device calls (the last one padded past n_ticks)
    against the fixture's episodes, run as one 30-tick segment, i.e. one ``rollout``:
    every stored array is bit-identical."""
    from sims import spartan_task as T

    cfg, out = tiny
    monkeypatch.setattr(T, "SEGMENT_S", 0.7)
    seen = []
    arrays = T.make_chunk_runner(cfg)(np.arange(cfg.episodes), progress=seen.append)
    assert seen == [7, 14, 21, 28, 30]
    for i in range(cfg.episodes):
        got = T.finish_episode(cfg, i, {k: v[i] for k, v in arrays.items()})
        ref = D.read_episode(out, i)
        assert sorted(got) == sorted(ref)
        for k in ref:
            assert np.array_equal(got[k], ref[k]), k


def test_chunk_stops_once_every_episode_has_ended():
    from sims.spartan_task import chunk_ended

    n, hold = 100, 5
    phase = np.zeros((2, 40), np.int32)
    phase[0, 20:] = 5
    assert not chunk_ended(phase, n, hold), "episode 1 has not reached phase 5"
    phase[1, 36:] = 5
    assert not chunk_ended(phase, n, hold), "episode 1 ends at tick 41, after the 40 run"
    phase[1, 35:] = 5
    assert chunk_ended(phase, n, hold)
    assert not chunk_ended(np.full((2, n), 5), n, hold), "all ticks run: nothing to stop"


def test_solver_mode_of_the_config():
    """``sim.solver``: loops on CPU for ``auto``; an unknown mode is one clear error."""
    from sims.env import solver_mode

    assert [solver_mode(m) for m in ("loops", "unrolled", "scanned")] == [
        "loops",
        "unrolled",
        "scanned",
    ]
    assert solver_mode("auto") == ("loops" if jax.devices()[0].platform == "cpu" else "unrolled")
    with pytest.raises(
        UserError, match="sim.solver='fast': use one of loops, unrolled, scanned, auto"
    ):
        solver_mode("fast")

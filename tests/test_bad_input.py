"""Bad input across the commands: exit status 2, one short message naming the culprit, no change.

Each case runs ``jspartan.cli.main`` in this process inside a scratch folder that holds
a small synthetic dataset and a few prepared files, and checks that

* the exit status is 2;
* stderr is at most two lines, the first ``jspartan: error: ...`` naming the offending
  option, key or file (the case's ``expect``);
* the scratch folder's files (names, bytes, modes) are exactly as before.

Every case is refused before any simulation, training step or compile, so the whole
table runs in seconds. The ``hypothesis`` test feeds random ``--set`` values to every
key of each packaged config: a value is either taken with the key's type or refused
with exit status 2 and one line, never a traceback.
"""

from __future__ import annotations

import json
import os
import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jspartan import cli
from jspartan.config import flat_items, load_config
from jspartan.data import dataset as D
from training.synthetic import write_synthetic_dataset

CSV_HEAD = "time_s,phase,left_verb,left_target,right_verb,right_target\n"
ROW = "0,reach,red_ring,idle,\n"


def _csv(*times) -> str:
    return CSV_HEAD + "".join(f"{t},{ROW}" for t in times)


def _swap_first_two(root):
    a, b = (os.path.join(root, D.episode_name(i)) for i in (0, 1))
    tmp = a + ".x"
    os.replace(a, tmp)
    os.replace(b, a)
    os.replace(tmp, b)


def _drop_last_entry(root):
    """A dataset whose generation stopped before its last episode."""
    m = D.read_manifest(root)
    D.write_manifest(root, dict(m, episodes=m["episodes"][:-1]))


def _truncate(path, keep=100):
    with open(path, "r+b") as f:
        f.truncate(keep)


def _workdir(root, name, *, other_config=False, broken=False):
    """A training workdir (config.json only) of the tiny config on dataset ``data``."""
    from training import checkpoint as ckpt

    wd = os.path.join(root, name)
    cfg = load_config("spartan:tiny", ["train.seed=9"] if other_config else [])
    ckpt.claim_workdir(
        wd, cfg, os.path.join(root, "data"), D.open_dataset(os.path.join(root, "data"))
    )
    if broken:
        with open(os.path.join(wd, "config.json"), "w") as f:
            f.write("{not json")
    return wd


def _video_dataset(root, name):
    """A converted-video dataset folder that holds episode 0."""
    out = os.path.join(root, name)
    sha = D.write_episode(out, 0, {"phase": [0], "verb": [[3, 3]], "target": [[13, 13]]})
    D.write_manifest(
        out,
        {
            "format": 1,
            "task": "spartan-video",
            "fps": 10.0,
            "episodes": [{"index": 0, "file": D.episode_name(0), "sha256": sha}],
        },
    )


def _setup(root):
    """The scratch folder every case starts from."""
    write_synthetic_dataset(os.path.join(root, "data"), n_episodes=3, n_frames=20, users=2)
    for name, change in (
        ("trunc", lambda r: _truncate(os.path.join(r, D.episode_name(0)))),
        ("swapped", _swap_first_two),
        ("missing", lambda r: os.remove(os.path.join(r, D.episode_name(1)))),
        ("partial", _drop_last_entry),
        ("badjson", lambda r: open(os.path.join(r, "manifest.json"), "wb").write(b"\x00\xff{")),
        ("foreign", lambda r: open(os.path.join(r, "manifest.json"), "w").write("[1, 2]")),
    ):
        shutil.copytree(os.path.join(root, "data"), os.path.join(root, name))
        change(os.path.join(root, name))
    files = {
        "afile": "x",
        "notds/keep.txt": "user data",
        "syntax.py": "def get_config(arg=None)\n    return 1\n",
        "wrongtype.py": "def get_config(arg=None):\n    return [1, 2]\n",
        "noget.py": "X = 1\n",
        "raises.py": "def get_config(arg=None):\n    return 1 / 0\n",
        "ok.csv": _csv(0, 1),
        "nan.csv": _csv("nan", 1),
        "neg.csv": _csv(-1, 1),
        "dup.csv": _csv(0, 1, 1),
        "unsorted.csv": _csv(0, 2, 1),
        "badverb.csv": CSV_HEAD + "0,0,poke,red_ring,idle,\n",
        "fake.mp4": "not a video",
        "preds.npz": "earlier predictions",
        "loop/summary.json": "{}",
        "scen_bad.json": json.dumps(
            {
                "format": 1,
                "kind": "jspartan-scenario",
                "seed": 0,
                "episode": 0,
                "expected": {},
                "loop": {
                    "perception": "oracle",
                    "physics": "kinematic",
                    "episode_s": 5.0,
                    "adversarial": 1.0,
                    "yield_alpha": 0.0,
                },
                "perturbation": {"ms_knots_m": [[0.0, 0.0, 0.5]] * 8, "conf_knots": [0.0] * 8},
            }
        ),  # fmt: skip
        "badweights/models/EdSkResNet.msgpack": "not msgpack",
    }
    for name, text in files.items():
        os.makedirs(os.path.dirname(os.path.join(root, name)) or root, exist_ok=True)
        with open(os.path.join(root, name), "w") as f:
            f.write(text)
    with open(os.path.join(root, "binary.csv"), "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe" * 20)
    _workdir(root, "wd")
    _workdir(root, "wd_broken", broken=True)
    _video_dataset(root, "videos")


G = ["generate", "--config", "spartan:tiny"]
T = ["train", "--config", "spartan:tiny", "--quiet"]
CV = ["convert-video", "--video", "fake.mp4", "--labels", "ok.csv"]
CL = ["closed-loop", "--physics", "kinematic"]
FS = ["falsify", "--episodes", "2", "--steps", "1"]

# (argv, what the message must name)
CASES = [
    # generate: options, config values, config files, output folder
    (["generate", "--task", "juggling", "--out", "new"], "juggling"),
    ([*G, "--episodes", "0", "--out", "new"], "--episodes"),
    ([*G, "--episodes", "2.5", "--out", "new"], "--episodes"),
    ([*G, "--users", "-3", "--out", "new"], "--users"),
    ([*G, "--seed", "-1", "--out", "new"], "--seed"),
    ([*G, "--out", "new", "--set", "sim.chunk=-1"], "sim.chunk"),
    ([*G, "--out", "new", "--set", "sim.chunk=0"], "sim.chunk"),
    ([*G, "--out", "new", "--set", "sim.chunk=2.7"], "sim.chunk"),
    ([*G, "--out", "new", "--set", "sim.chunk=True"], "sim.chunk"),
    ([*G, "--out", "new", "--set", "render.randomize=1"], "render.randomize"),
    ([*G, "--out", "new", "--set", "sim.chunks=3"], "sim.chunk"),
    ([*G, "--out", "new", "--set", "sim.episode_s_max=nan"], "sim.episode_s_max"),
    ([*G, "--out", "new", "--set", "sim.episode_s_max=-5"], "sim.episode_s_max"),
    ([*G, "--out", "new", "--set", "sim.solver=fast"], "sim.solver"),
    ([*G, "--out", "new", "--set", "model.image_size=64"], "model.image_size"),
    ([*G, "--out", "new", "--set", "noequals"], "noequals"),
    ([*G, "--out", "new", "--set", "sim=3"], "sim"),
    (["generate", "--config", "nowhere/spartan.py", "--out", "new"], "nowhere/spartan.py"),
    (["generate", "--config", "syntax.py", "--out", "new"], "syntax.py"),
    (["generate", "--config", "wrongtype.py", "--out", "new"], "wrongtype.py"),
    (["generate", "--config", "noget.py", "--out", "new"], "noget.py"),
    (["generate", "--config", "raises.py", "--out", "new"], "raises.py"),
    (["generate", "--config", "spartan:huge", "--out", "new"], "huge"),
    (["generate", "--config", "saras:tiny", "--out", "new"], "saras"),
    ([*G, "--out", "afile"], "--out"),
    ([*G, "--out", "afile/sub"], "--out"),
    ([*G, "--out", "notds"], "--out"),
    ([*G, "--out", "data"], "another config"),
    ([*G, "--out", "badjson"], "manifest.json"),
    ([*G, "--out", "foreign"], "manifest.json"),
    (["generate", "--out"], "--out"),
    # stats: missing, damaged and edited datasets
    (["stats", "nowhere"], "nowhere"),
    (["stats", "afile"], "afile"),
    (["stats", "trunc"], "ep_00000.npz"),
    (["stats", "trunc", "--no-verify"], "ep_00000.npz"),
    (["stats", "swapped"], "ep_00000.npz"),
    (["stats", "missing"], "missing"),
    (["stats", "partial"], "partial"),
    (["stats", "badjson"], "manifest.json"),
    (["stats", "foreign"], "manifest.json"),
    # show-config
    (["show-config", "nowhere.py"], "nowhere.py"),
    (["show-config", "spartan", "--set", "train.lr1=abc"], "train.lr1"),
    (["show-config", "spartan", "--set", "train.batch_size=1e3"], "train.batch_size"),
    (["show-config", "saras", "--set", "train.variants=('Foo',)"], "train.variants"),
    (["show-config"], "config"),
    # train: checked before the workdir or config.json is written
    ([*T, "--workdir", "newwd", "--data", "nowhere"], "nowhere"),
    ([*T, "--workdir", "newwd", "--data", "trunc"], "ep_00000.npz"),
    ([*T, "--workdir", "newwd", "--data", "videos"], "--data"),
    ([*T, "--workdir", "afile", "--data", "data"], "--workdir"),
    ([*T, "--workdir", "notds", "--data", "data"], "notds"),
    ([*T, "--workdir", "newwd", "--data", "data", "--set", "train.renderer=foo"], "train.renderer"),
    ([*T, "--workdir", "wd", "--data", "data", "--set", "train.seed=3"], "another config"),
    ([*T, "--workdir", "wd_broken", "--data", "data"], "config.json"),
    (
        [
            *T,
            "--workdir",
            "newwd",
            "--data",
            "data",
            "--set",
            "train.split=users",
            "--set",
            "train.n_users_out=2",
        ],
        "n_users_out",
    ),  # fmt: skip
    (["train", "--config", "saras:tiny", "--workdir", "newwd", "--data", "data"], "--data"),
    # eval
    (["eval", "--workdir", "nowhere"], "nowhere"),
    (["eval", "--workdir", "wd"], "no checkpoint"),
    (["eval", "--workdir", "wd_broken"], "config.json"),
    (["eval", "--workdir", "wd", "--predictions", "preds.npz"], "--predictions"),
    (["eval", "--workdir", "wd", "--split", "bogus"], "--split"),
    # convert-video: inputs, annotation rules, the output dataset
    (["convert-video", "--video", "none.mp4", "--labels", "ok.csv", "--out", "v"], "--video"),
    (["convert-video", "--video", "fake.mp4", "--labels", "none.csv", "--out", "v"], "--labels"),
    ([*CV[:3], "--labels", "binary.csv", "--out", "v"], "binary.csv"),
    ([*CV[:3], "--labels", "nan.csv", "--out", "v"], "nan.csv"),
    ([*CV[:3], "--labels", "neg.csv", "--out", "v"], "neg.csv"),
    ([*CV[:3], "--labels", "dup.csv", "--out", "v"], "dup.csv"),
    ([*CV[:3], "--labels", "unsorted.csv", "--out", "v"], "unsorted.csv"),
    ([*CV[:3], "--labels", "badverb.csv", "--out", "v"], "left_verb"),
    ([*CV, "--out", "v"], "fake.mp4"),
    ([*CV, "--out", "videos"], "--overwrite"),
    ([*CV, "--out", "notds"], "--out"),
    ([*CV, "--out", "data"], "--out"),
    ([*CV, "--out", "v", "--size", "0"], "--size"),
    ([*CV, "--out", "v", "--index", "-1"], "--index"),
    ([*CV, "--out", "v", "--size", "5000"], "--size"),
    # closed-loop: options and outputs, before any episode runs
    ([*CL, "--episodes", "0"], "--episodes"),
    ([*CL, "--yield-alpha", "2"], "--yield-alpha"),
    ([*CL, "--adversarial", "-0.1"], "--adversarial"),
    ([*CL, "--episode-s", "0"], "--episode-s"),
    ([*CL, "--batch", "-1"], "--batch"),
    ([*CL, "--perception", "bogus"], "--perception"),
    ([*CL, "--out", "loop"], "--out"),
    ([*CL, "--out", "afile"], "--out"),
    ([*CL, "--perception", "model", "--workdir", "nodir", "--out", "new"], "--workdir"),
    (
        [*CL, "--perception", "model", "--workdir", "badweights", "--config", "saras:tiny"],
        "EdSkResNet.msgpack",
    ),  # fmt: skip
    # closed-loop --scenario: the file is checked before any episode runs
    ([*CL, "--scenario", "none.json", "--out", "new"], "--scenario"),
    ([*CL, "--scenario", "afile", "--out", "new"], "afile"),
    ([*CL, "--scenario", "loop/summary.json", "--out", "new"], "not a scenario"),
    ([*CL, "--scenario", "scen_bad.json", "--out", "new"], "ms knot"),
    # falsify: options and outputs
    (["falsify", "--episodes", "0"], "--episodes"),
    (["falsify", "--steps", "-2"], "--steps"),
    ([*FS, "--budget", "bogus"], "--budget"),
    ([*FS, "--perception", "bogus"], "--perception"),
    ([*FS, "--perception", "model", "--workdir", "nowhere"], "--workdir"),
    ([*FS, "--lr", "0"], "--lr"),
    ([*FS, "--episode-s", "nan"], "--episode-s"),
    ([*FS, "--out", "afile"], "--out"),
    ([*FS, "--out", "notds/keep.txt/x"], "--out"),
    ([*FS, "--out", "loop"], "--out"),
    # demo and the command itself
    (["demo", "--out", "notds"], "--out"),
    (["demo", "--out", "afile"], "--out"),
    (["frobnicate"], "frobnicate"),
    (["bench"], "target"),
    (["bench", "warp"], "warp"),
]


def _snapshot(root):
    out = {}
    for folder, dirs, names in os.walk(root):
        for n in dirs + names:
            path = os.path.join(folder, n)
            key = os.path.relpath(path, root)
            mode = os.stat(path).st_mode
            out[key] = (mode, None if os.path.isdir(path) else open(path, "rb").read())
    return out


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("bad"))
    _setup(root)
    return root, _snapshot(root)


def test_enough_cases():
    assert len(CASES) >= 40
    assert len({c[0][0] for c in CASES}) >= 8  # every command


@pytest.mark.parametrize("argv, expect", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_input(argv, expect, scratch, monkeypatch, capsys):
    root, before = scratch
    monkeypatch.chdir(root)
    assert cli.main(list(argv)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert 1 <= len(err) <= 2 and err[0].startswith("jspartan: error: "), err
    assert expect in err[0], err
    assert _snapshot(root) == before


def _keys(spec):
    return [k for k, v in flat_items(load_config(spec)) if k not in ("task", "variant")]


VALUE = st.one_of(
    st.integers(-(10**12), 10**12).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.booleans().map(str),
    st.sampled_from(["true", "none", "None", "()", "(1, 2)", "('a',)", "[0.5]", "{}", "1e3"]),
    st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=12),
)


@pytest.mark.parametrize("spec", ["spartan:tiny", "spartan:default", "saras:tiny"])
@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_fuzz_set_values(spec, data, capsys):
    key = data.draw(st.sampled_from(_keys(spec)), label="key")
    raw = data.draw(VALUE, label="value")
    old = dict(flat_items(load_config(spec)))[key]
    code = cli.main(["show-config", spec, "--set", f"{key}={raw}"])
    out = capsys.readouterr()
    if code == 0:
        new = dict(flat_items(load_config(spec, [f"{key}={raw}"])))[key]
        assert type(new) is type(old) or old is None, (key, raw, new)
    else:
        err = out.err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("jspartan: error: "), err
        assert key.split(".")[0] in err[0], err
    json.dumps(str(out.out))  # printable


@pytest.mark.parametrize(
    "argv",
    [
        [*G, "--out", "ro/new"],
        [*T, "--workdir", "ro/wd", "--data", "data"],
        [*CV, "--out", "ro/v"],
        ["eval", "--workdir", "wd", "--predictions", "ro/p.npz"],
        [*CL, "--out", "ro/loop"],
        [*FS, "--out", "ro/f"],
    ],
    ids=lambda a: a[0],
)
def test_unwritable_output_folder(argv, scratch, monkeypatch, capsys):
    """An output under a folder the user cannot write (simulated: the suite may run as root,
    whom permissions do not stop) is refused naming the option, before anything is written."""
    root, before = scratch
    monkeypatch.chdir(root)
    ro = os.path.join(root, "ro")
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, m: False if p == ro else real(p, m))
    os.makedirs(ro)
    try:
        assert cli.main(list(argv)) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is not writable" in err[0] and "--" in err[0], err
        assert os.listdir(ro) == []
    finally:
        os.rmdir(ro)
    assert _snapshot(root) == before

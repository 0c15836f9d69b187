"""Every command of the README's CLI table exists, answers ``--help``, and runs.

``--help`` of every command and bench target runs in this process (argparse exits 0
after printing the usage). The cheapest real invocation runs here for the commands
no other test runs; for the others :data:`RUN_ELSEWHERE` names the test that does,
and a test checks that the named file still invokes the command.
"""

import os
import re

import numpy as np
import pytest

from jspartan import cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# command (or "bench TARGET") -> the test file that runs it for real.
RUN_ELSEWHERE = {
    "demo": "test_demo.py",
    "generate": "test_sims_sharded.py",
    "train": "test_training_resume.py",
    "eval": "test_training_resume.py",
    "results": "test_results_cli.py",
    "convert-video": "test_data_videos.py",
    "bench model": "test_models_bench.py",
    "bench metrics": "test_metrics_misc.py",
    "bench all": "test_bench_suite.py",
}


def _readme_commands() -> set[str]:
    """Command names of the README's CLI table, bench targets as ``bench TARGET``."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    table = text.split("## CLI", 1)[1].split("\n\n", 2)[1]
    out = set()
    for m in re.finditer(r"^\| `jspartan ([a-z-]+)(?: ([a-z|\\]+))?", table, re.M):
        name, rest = m.group(1), m.group(2)
        if name == "bench":
            out |= {f"bench {t}" for t in rest.replace("\\", "").split("|")}
        else:
            out.add(name)
    return out


def _all_commands() -> set[str]:
    return set(cli.COMMANDS) | {f"bench {t}" for t in cli.BENCHES}


def test_readme_table_lists_exactly_the_commands():
    listed = _readme_commands()
    assert listed, "no CLI table found in README.md"
    assert listed == _all_commands()


@pytest.mark.parametrize("command", sorted(_all_commands()))
def test_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([*command.split(), "--help"])
    assert e.value.code == 0
    assert f"usage: jspartan {command}" in capsys.readouterr().out


@pytest.mark.parametrize("command", sorted(RUN_ELSEWHERE))
def test_run_elsewhere_still_runs_it(command):
    """The test named in RUN_ELSEWHERE invokes the command."""
    with open(os.path.join(ROOT, "tests", RUN_ELSEWHERE[command]), encoding="utf-8") as f:
        src = f.read()
    words = command.split()
    assert re.search(r'"' + r'",\s*"'.join(map(re.escape, words)) + r'"', src), command


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    from training.synthetic import write_synthetic_dataset

    root = str(tmp_path_factory.mktemp("cli") / "data")
    write_synthetic_dataset(root, n_episodes=2, n_frames=20, users=2)
    return root


def test_stats(tiny_data, capsys):
    assert cli.main(["stats", tiny_data, "--json", "--no-verify"]) == 0
    assert '"episodes": 2' in capsys.readouterr().out


def test_show_config(capsys):
    assert cli.main(["show-config", "spartan:tiny"]) == 0
    out = capsys.readouterr().out
    assert "variant: tiny" in out and "backbone: tiny" in out


def test_render_writes_png_frames(tiny_data, tmp_path):
    import imageio.v2 as imageio

    out = str(tmp_path / "frames")
    assert cli.main(["render", tiny_data, "--episode", "1", "--out", out, "--size", "16"]) == 0
    names = sorted(os.listdir(out))
    assert names[:2] == ["frame_00000.png", "frame_00010.png"]
    img = imageio.imread(os.path.join(out, names[0]))
    assert img.shape == (16, 16, 3) and img.dtype == np.uint8 and img.std() > 0
    # Frames are not replaced without --overwrite, and the refusal writes nothing.
    before = {n: os.path.getmtime(os.path.join(out, n)) for n in names}
    assert cli.main(["render", tiny_data, "--episode", "1", "--out", out]) == 2
    assert before == {n: os.path.getmtime(os.path.join(out, n)) for n in os.listdir(out)}
    assert cli.main(["render", tiny_data, "--episode", "7", "--out", str(tmp_path / "x")]) == 2
    assert not os.path.exists(tmp_path / "x")


def test_closed_loop_kinematic_oracle(tmp_path, capsys):
    out = str(tmp_path / "loop")
    argv = ["closed-loop", "--physics", "kinematic", "--episodes", "1", "--episode-s", "0.3",
            "--no-video", "--json", "--out", out]  # fmt: skip
    assert cli.main(argv) == 0
    assert "success_rate" in capsys.readouterr().out

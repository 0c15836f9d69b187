"""No code path of jspartan imports torch.

Why: torch imported into a process that already runs a CUDA JAX backend can end it with
no traceback (a oneMKL load failure of ``libtorch_cpu.so``), and PyTorch is installed
beside JAX on most machines of this field. The test puts a ``torch`` package first on the
path whose import ends the process with status 3, then, in that process, imports every
module of the library and runs a tiny train, eval, closed loop (model perception,
kinematic arms) and a bench target (whose subprocess inherits the path). Compared
against: exit status 0 and each command's own result; status 3 names torch.
"""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCRIPT = r"""
import importlib, json, os, pkgutil, sys
data, work = sys.argv[1], sys.argv[2]
import common, jspartan, mpc, sims, training, configs
for pkg in (common, jspartan, sims, mpc, training, configs):
    for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(m.name)
from jspartan import cli
from training.synthetic import write_synthetic_dataset
write_synthetic_dataset(data, n_episodes=2, n_frames=20, users=2)
sets = sum([["--set", s] for s in ("train.renderer=splat", "train.max_steps=2")], [])
wd = os.path.join(work, "wd")
assert cli.main(["train", "--config", "configs/spartan.py:tiny", "--workdir", wd,
                 "--data", data, "--quiet", *sets]) == 0
assert any(n.startswith("events.out.tfevents") for n in os.listdir(os.path.join(wd, "tb")))
assert cli.main(["eval", "--workdir", wd, "--json"]) == 0
assert cli.main(["closed-loop", "--perception", "model", "--random-weights",
                 "--config", "configs/saras.py:tiny", "--physics", "kinematic", "--episodes", "1",
                 "--episode-s", "0.2",
                 "--no-video", "--json", "--out", os.path.join(work, "loop")]) == 0
assert cli.main(["bench", "all", "--quick", "--only", "metrics",
                 "--out", os.path.join(work, "bench")]) == 0
print("NO-TORCH-OK")
"""


def test_no_command_imports_torch(tmp_path):
    poison = tmp_path / "poison" / "torch"
    poison.mkdir(parents=True)
    (poison / "__init__.py").write_text("import os\nos._exit(3)\n")
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS="--xla_backend_optimization_level=0")
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "poison"), ROOT, env.get("PYTHONPATH", "")])
    # The poison works: importing torch ends a process with status 3.
    p = subprocess.run([sys.executable, "-c", "import torch"], env=env, timeout=60)
    assert p.returncode == 3
    p = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "data"), str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode != 3, "a code path imported torch:\n" + p.stderr[-3000:]
    assert p.returncode == 0, p.stderr[-3000:]
    assert "NO-TORCH-OK" in p.stdout

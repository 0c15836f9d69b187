"""The settings every config reads on an accelerator, resolved on a CPU.

``common.platforms`` decides what a platform reads; these tests resolve the ``gpu``
branch (and the ``cpu`` one) of every task and variant of the packaged configs, through
the rules and through the callers that read them (dataset chunking, the solver mode, the
networks' dtypes), so a key that only an accelerator reads cannot be missing. Compared
against: the values the configs and docs/SIMULATOR.md state (46 SPARTAN episodes in one
chunk on an accelerator, unrolled solver loops, bfloat16 networks, the MuJoCo C rule).
"""

import pytest

from common import platforms as P
from common.errors import UserError
from jspartan.config import load_config
from jspartan.models import DTYPES

VARIANTS = {
    "spartan": ("default", "cpu", "demo", "tiny"),
    "saras": ("default", "results", "cpu", "demo", "tiny"),
}
SPECS = [f"{task}:{v}" for task, vs in VARIANTS.items() for v in vs]


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("platform", ["gpu", "cpu"])
def test_every_config_resolves_on_every_platform(spec, platform):
    from jspartan.data.generate import chunk_size

    cfg = load_config(spec)
    s = P.resolve(cfg, platform, n_devices=1, cores=16)
    assert 1 <= s.chunk <= cfg.episodes
    assert chunk_size(cfg, platform, 1) == s.chunk  # the generator reads the same rule
    assert chunk_size(cfg, platform, 4) % 4 == 0
    assert s.physics in ("mjx", "mujoco")
    assert s.solver == ("unrolled" if platform == "gpu" and cfg.sim.solver == "auto" else "loops")
    assert s.dtype in DTYPES
    assert 1 <= s.loop_batch <= (4096 if platform == "gpu" else 8)
    if cfg.task == "saras":
        assert s.physics == "mjx"  # the SARAS generator has the MJX path only


def test_the_full_configs_on_one_accelerator():
    sp = P.resolve(load_config("spartan:default"), "gpu", cores=16)
    assert (sp.chunk, sp.physics, sp.solver, sp.dtype) == (46, "mujoco", "unrolled", "bfloat16")
    # Few host cores for the batch: MJX.
    assert P.resolve(load_config("spartan:default"), "gpu", cores=4).physics == "mjx"
    sa = P.resolve(load_config("saras:default"), "gpu", cores=16)
    assert (sa.chunk, sa.physics, sa.solver, sa.dtype) == (15, "mjx", "unrolled", "bfloat16")
    cpu = P.resolve(load_config("spartan:cpu"), "cpu", cores=2)
    assert (cpu.chunk, cpu.physics, cpu.solver, cpu.dtype) == (16, "mujoco", "loops", "float32")


def test_the_physics_rule():
    n = P.MJC_SCENES_PER_CORE
    assert P.physics("auto", "gpu", 16 * n, cores=16) == "mujoco"
    assert P.physics("auto", "gpu", 16 * n + 1, cores=16) == "mjx"
    assert P.physics("auto", "gpu", None) == "mjx"
    assert P.physics("auto", "cpu", 10**6, cores=1) == "mujoco"
    assert P.physics("mjx", "cpu", 1) == "mjx" and P.physics("mujoco", "gpu", 10**6) == "mujoco"
    with pytest.raises(UserError, match="sim.physics='bullet'"):
        P.physics("bullet", "gpu", 4)
    with pytest.raises(UserError, match="--solver='fast'"):
        P.solver("fast", "cpu", "--solver")


def test_the_callers_follow_the_platform(monkeypatch):
    """The simulator's solver mode and the networks' ``auto`` dtype read the platform here."""
    from jspartan.models import EdSkResNet
    from sims.env import solver_mode
    from training import pipeline as PL

    monkeypatch.setattr(P, "current_platform", lambda: "gpu")
    assert solver_mode("auto") == "unrolled"
    cfg = load_config("spartan:tiny")
    assert cfg.model.dtype == "auto"
    assert PL.build_model(cfg).dtype == DTYPES["bfloat16"]
    sa = load_config("saras:tiny", ["model.dtype=auto"])
    assert EdSkResNet.from_config(sa.model).dtype == DTYPES["bfloat16"]
    monkeypatch.setattr(P, "current_platform", lambda: "cpu")
    assert solver_mode("auto") == "loops"
    assert PL.build_model(cfg).dtype == DTYPES["float32"]
    assert EdSkResNet.from_config(sa.model).dtype == DTYPES["float32"]


def test_loop_batch():
    assert P.loop_batch(10_000, "gpu") == 4096 and P.loop_batch(100, "gpu") == 100
    assert P.loop_batch(100, "cpu") == 8 and P.loop_batch(100, "cpu", batch=32) == 32

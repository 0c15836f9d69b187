"""Test settings shared by every test: CPU only, a persistent compilation cache."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")
# One cache for all test workers (and the CLI subprocesses they start): the rollout and
# network compiles dominate the suite's time on CPU.
os.environ.setdefault(
    "JSPARTAN_CACHE_DIR", os.path.join(os.path.dirname(os.path.dirname(__file__)), ".cache", "xla")
)

from jspartan import jaxcache  # noqa: E402

jaxcache.enable()

# Dispatch order to the pytest-xdist workers (``--dist loadgroup --no-loadscope-reorder`` in
# pyproject.toml; one xdist_group runs on one worker, in collection order). Compiles dominate
# the suite on a cold cache, so:
# * group "sim-data" (the tiny SPARTAN and SARAS datasets, the sharded generation, then the
#   demo subprocess) runs in one chain: the later tests load the earlier ones' rollout
#   programs from the shared cache instead of compiling them again;
# * modules with an expensive module fixture are one group each (built once, not per worker);
# * the long single tests start first, so none of them is left running alone at the end.
_FIRST = (
    "test_sims_dataset.py",
    "test_saras_task.py",
    "test_sims_sharded.py",
    "test_demo.py",
    "test_training_resume.py",
    "test_results_cli.py",
    "test_saras_training.py",
    "test_loop.py",
    "test_operators.py",
    "test_sims_physics.py",
    "test_mpc_pallas.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(_FIRST)))  # stable within a module

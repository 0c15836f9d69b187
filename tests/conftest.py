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

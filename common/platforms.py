"""What a config reads on each platform: the one place that resolves platform-dependent
settings (``auto`` values and the accelerator-only keys).

Every caller that behaves differently on a CPU and on an accelerator asks here, with the
platform as an argument, so a CPU test can resolve the accelerator branch of every config
(``tests/test_platforms.py``). :func:`resolve` gives all of one config's settings at once;
the single rules (:func:`solver`, :func:`physics`, :func:`compute_dtype`,
:func:`dataset_chunk`, :func:`loop_batch`) are what the simulator, the trainer and the
closed loop call.

Platforms are JAX's backend names: ``cpu``, ``gpu`` (CUDA or ROCm), ``tpu``.
"""

from __future__ import annotations

import dataclasses
import os

from common.errors import UserError

SOLVER_MODES = ("loops", "unrolled", "scanned", "auto")
PHYSICS_MODES = ("mjx", "mujoco", "auto")
# ``sim.physics=auto`` on an accelerator: MuJoCo C over the host's cores while a chunk has
# at most this many scenes per core, MJX above. From the measured rates (docs/SIMULATOR.md,
# "Physics"): MuJoCo C runs ~19 simulated s per wall s per core plus a per-tick operator
# cost on the host, ~120 sim-s/s at 46 scenes on 16 cores; MJX on one H100 grows with the
# batch, 28 sim-s/s at 46 scenes and 1,332 at 1,024, and passes MuJoCo C near 12 scenes
# per core. 8 leaves a margin for slower host cores.
MJC_SCENES_PER_CORE = 8
# Closed-loop episodes per vmapped call when the command does not say.
LOOP_BATCH = {"cpu": 8, "accelerator": 4096}


def current_platform() -> str:
    """JAX's default backend: ``cpu``, ``gpu`` or ``tpu``."""
    import jax

    return jax.default_backend()


def host_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _check(mode: str, modes: tuple, what: str) -> None:
    if mode not in modes:
        raise UserError(f"{what}={mode!r}: use one of {', '.join(modes)}")


def solver(mode: str, platform: str, what: str = "sim.solver") -> str:
    """MJX's solver loops: ``auto`` is ``unrolled`` on an accelerator (on one H100 1.30x the
    scanned step at the dataset's 46 scenes and 1.13x at 4096 envs, docs/bench/sim.md),
    MJX's own ``loops`` on CPU."""
    _check(mode, SOLVER_MODES, what)
    if mode == "auto":
        return "loops" if platform == "cpu" else "unrolled"
    return mode


def physics(
    mode: str, platform: str, scenes: int | None = None, cores: int | None = None,
    what: str = "sim.physics",
) -> str:  # fmt: skip
    """The ring physics of a chunk of ``scenes``: ``auto`` is MuJoCo C on a CPU and, on an
    accelerator, MuJoCo C while ``scenes <= MJC_SCENES_PER_CORE * cores`` (the host's cores
    by default), MJX above (and when ``scenes`` is not given)."""
    _check(mode, PHYSICS_MODES, what)
    if mode != "auto":
        return mode
    if platform == "cpu":
        return "mujoco"
    if scenes is None:
        return "mjx"
    cores = host_cores() if cores is None else int(cores)
    return "mujoco" if scenes <= MJC_SCENES_PER_CORE * cores else "mjx"


def compute_dtype(name: str, platform: str) -> str:
    """``model.dtype``: ``auto`` is bfloat16 on an accelerator (tensor cores), float32 on CPU."""
    if name != "auto":
        return name
    return "float32" if platform == "cpu" else "bfloat16"


def dataset_chunk(cfg, platform: str, n_devices: int) -> int:
    """Episodes per vmapped call of dataset generation: a function of the config and the
    machine only (so a resumed run compiles the same batch shape and writes the same bytes).

    CPU: ``sim.chunk`` (small: XLA deadlock with large MJX batches, docs/bench/sim.md);
    accelerators: ``sim.chunk_gpu``, or ``sim.chunk`` for a config without one; never more
    than the dataset's episodes; rounded up to a multiple of the device count, so that
    episodes shard evenly.
    """
    sim = cfg.sim
    chunk = int(sim.chunk) if platform == "cpu" else int(sim.get("chunk_gpu", sim.chunk))
    chunk = min(chunk, int(cfg.episodes))
    return -(-chunk // n_devices) * n_devices


def loop_batch(episodes: int, platform: str, batch: int = 0) -> int:
    """Closed-loop episodes per vmapped call: ``batch`` when given (> 0), else up to 4096 on
    an accelerator and 8 on CPU."""
    if batch > 0:
        return int(batch)
    cap = LOOP_BATCH["cpu" if platform == "cpu" else "accelerator"]
    return min(int(episodes), cap)


@dataclasses.dataclass(frozen=True)
class Settings:
    """Everything a config reads that depends on the platform.

    Fields: ``platform``; ``chunk`` (episodes per generation call); ``physics`` (of a chunk
    of that size; ``mjx`` for tasks without a MuJoCo C path); ``solver`` (MJX's loops);
    ``dtype`` (the network's compute dtype); ``loop_batch`` (closed-loop episodes per call
    for the config's episodes); ``cores`` (host cores the physics rule assumed).
    """

    platform: str
    chunk: int
    physics: str
    solver: str
    dtype: str
    loop_batch: int
    cores: int


# Tasks whose dataset generator has a MuJoCo C path (sims.spartan_task).
MJC_TASKS = ("spartan",)


def resolve(cfg, platform: str | None = None, n_devices: int = 1, cores: int | None = None):
    """The :class:`Settings` of ``cfg`` on ``platform`` (default: this process's) with
    ``n_devices`` devices and ``cores`` host cores (default: this host's)."""
    platform = platform or current_platform()
    cores = host_cores() if cores is None else int(cores)
    chunk = dataset_chunk(cfg, platform, n_devices)
    mode = cfg.sim.get("physics", "mjx")
    phys = physics(mode, platform, chunk, cores)
    if cfg.get("task") not in MJC_TASKS and phys == "mujoco":
        phys = "mjx" if mode == "auto" else phys
    return Settings(
        platform=platform,
        chunk=chunk,
        physics=phys,
        solver=solver(cfg.sim.get("solver", "loops"), platform),
        dtype=compute_dtype(cfg.model.get("dtype", "float32"), platform),
        loop_batch=loop_batch(int(cfg.episodes), platform),
        cores=cores,
    )

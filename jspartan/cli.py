"""The ``jspartan`` command.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; only the chosen module is imported, so ``jspartan
--help`` stays fast and one broken subsystem cannot break the others.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from jspartan.errors import UserError


def _default_gl() -> None:
    """Headless OpenGL for MuJoCo's renderer (video export), set before mujoco loads.

    Only where libEGL exists: with ``MUJOCO_GL=egl`` and no libEGL, ``import mujoco``
    itself fails, which would break every command, not just video export (seen on a
    GPU machine without EGL).
    """
    import ctypes.util

    if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"


_default_gl()

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("jspartan.demo", "run the whole pipeline on an embedded default"),
    "generate": ("sims.generate", "generate a simulated dataset (batched MJX rollouts)"),
    "stats": ("jspartan.data.stats", "print the statistics of a generated dataset"),
    "render": ("sims.export", "render an episode of a dataset to PNG/MP4"),
    "train": ("training.cli", "train a model from a config"),
    "eval": ("training.evaluate", "evaluate a trained model on a dataset"),
    "closed-loop": ("jspartan.loop_cli", "run closed-loop handover episodes"),
    "results": ("training.results_cli", "every table of both papers, resumably (--scale cpu)"),
    "show-config": ("jspartan.show_config", "print a config with all its keys"),
    "convert-video": (
        "jspartan.data.videos",
        "convert your own video + annotation CSV to an episode",
    ),
}

# bench target -> (module, help)
BENCHES: dict[str, tuple[str, str]] = {
    "sim": ("sims.bench", "physics steps/s, rollout speed, render frames/s"),
    "mpc": ("mpc.bench", "batched MPC against OSQP"),
    "model": ("jspartan.models.bench", "streaming latency and backbone throughput"),
    "metrics": ("jspartan.metrics.bench", "all metrics over a 46-episode benchmark"),
    "loop": ("jspartan.loop_bench", "closed-loop throughput with time split"),
    "train": ("training.bench", "training step throughput"),
}


def _fail(msg: str) -> int:
    print(f"jspartan: error: {msg}", file=sys.stderr)
    return 2


def _build(argv: list[str]) -> tuple[argparse.ArgumentParser, object]:
    parser = argparse.ArgumentParser(prog="jspartan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = argv[0] if argv else None
    module = None
    for name, (modname, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        if name == chosen:
            module = importlib.import_module(modname)
            module.add_arguments(p)
    pb = sub.add_parser("bench", help="speed benchmarks (see docs/BENCHMARKS.md)")
    bsub = pb.add_subparsers(dest="target", metavar="TARGET")
    for name, (modname, help_) in BENCHES.items():
        p = bsub.add_parser(name, help=help_)
        if chosen == "bench" and len(argv) > 1 and argv[1] == name:
            module = importlib.import_module(modname)
            module.add_arguments(p)
    return parser, module


def _maybe_distributed() -> None:
    """Multi-host runs: join the process group when the usual variables are set.

    ``jax.distributed.initialize()`` reads JAX_COORDINATOR_ADDRESS /
    JAX_NUM_PROCESSES / JAX_PROCESS_ID (or a cluster environment such as SLURM);
    after it, ``jax.devices()`` spans every host and the sharded generation and
    training use them all.
    """
    if os.environ.get("JAX_COORDINATOR_ADDRESS") or os.environ.get("SLURM_NTASKS", "1") != "1":
        import jax

        jax.distributed.initialize()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser, module = _build(argv)
    except ModuleNotFoundError as e:
        return _fail(f"this subcommand is not available in this install ({e.name} missing)")
    args = parser.parse_args(argv)
    if module is None:
        parser.print_help()
        return 0 if not argv else 2
    try:
        from jspartan import jaxcache

        jaxcache.enable()
        _maybe_distributed()
        return int(module.run(args) or 0)
    except UserError as e:
        return _fail(str(e))
    except KeyboardInterrupt:
        return _fail("interrupted; finished outputs are kept, re-run the same command to resume")


if __name__ == "__main__":
    sys.exit(main())

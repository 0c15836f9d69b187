"""The ``jspartan`` command.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; only the chosen module is imported, so ``jspartan
--help`` stays fast and one broken subsystem cannot break the others.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys

from common.errors import UserError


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
    "generate": ("jspartan.data.generate", "generate a simulated dataset (batched MJX rollouts)"),
    "stats": ("jspartan.data.stats", "print the statistics of a generated dataset"),
    "render": ("jspartan.render_cli", "render an episode of a dataset to PNG frames"),
    "train": ("training.cli", "train a model from a config"),
    "eval": ("training.evaluate", "evaluate a trained model on a dataset"),
    "closed-loop": ("jspartan.loop_cli", "run closed-loop handover episodes"),
    "falsify": (
        "jspartan.falsify_cli",
        "search the closed loop's worst cases (gradient vs random)",
    ),
    "results": ("training.results_cli", "every table of both papers, resumably (--scale cpu)"),
    "show-config": ("jspartan.show_config", "print a config with all its keys"),
    "convert-video": (
        "jspartan.data.videos",
        "convert your own video + annotation CSV to an episode",
    ),
}

# bench target -> (module, help); every benchmark lives in jspartan/bench/.
BENCHES: dict[str, tuple[str, str]] = {
    "sim": ("jspartan.bench.sim", "physics steps/s, rollout speed, render frames/s"),
    "mpc": ("jspartan.bench.mpc", "batched MPC against OSQP"),
    "model": ("jspartan.bench.model", "streaming latency and backbone throughput"),
    "metrics": ("jspartan.bench.metrics", "all metrics over a 46-episode benchmark"),
    "loop": ("jspartan.bench.loop", "closed-loop throughput with time split"),
    "train": ("jspartan.bench.train", "training step throughput"),
    "all": ("jspartan.bench.suite", "every benchmark above: one JSON and one table (resumable)"),
}


# Commands that read a dataset: they take --no-verify (skip the checksum check, for speed).
READS_DATASET = ("stats", "render", "train", "eval")


def _fail(msg: str) -> int:
    """Prints the message's first line (JAX appends a traceback note to errors raised while
    tracing) and returns the exit status of bad input."""
    first = (msg.strip().splitlines() or [""])[0]
    print(f"jspartan: error: {first}", file=sys.stderr)
    return 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one-line UserErrors (no usage block)."""

    def error(self, message: str):
        raise UserError(f"{self.prog}: {message} (see `{self.prog} --help`)")


def _add_no_verify(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-verify",
        action="store_true",
        help="do not check the dataset's files against its manifest's checksums (faster)",
    )


def _build(argv: list[str]) -> tuple[argparse.ArgumentParser, object]:
    parser = _Parser(prog="jspartan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = argv[0] if argv else None
    module = None
    for name, (modname, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        if name == chosen:
            module = importlib.import_module(modname)
            module.add_arguments(p)
            if name in READS_DATASET:
                _add_no_verify(p)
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
    try:
        args = parser.parse_args(argv)
    except UserError as e:
        return _fail(str(e))
    if module is None and not argv:
        parser.print_help()
        return 0
    if module is None:
        if argv[0] == "bench":
            return _fail(
                f"bench needs a target: one of {', '.join(BENCHES)} (see `jspartan bench --help`)"
            )
        return _fail("choose a command (see `jspartan --help`)")
    try:
        with _verify_setting(getattr(args, "no_verify", False)):
            from jspartan import jaxcache

            jaxcache.enable()
            _maybe_distributed()
            return int(module.run(args) or 0)
    except UserError as e:
        return _fail(str(e))
    except KeyboardInterrupt:
        return _fail("interrupted; finished outputs are kept, re-run the same command to resume")


@contextlib.contextmanager
def _verify_setting(no_verify: bool):
    """``--no-verify`` for the duration of one command (restored after it)."""
    if not no_verify:
        yield
        return
    from jspartan.data import dataset

    dataset.set_verify_default(False)
    try:
        yield
    finally:
        dataset.set_verify_default(True)


if __name__ == "__main__":
    sys.exit(main())

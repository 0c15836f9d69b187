"""``jspartan bench all``: every benchmark in one run, one JSON and one markdown table.

    jspartan bench all --out DIR            # the GPU suite (each benchmark's own sizes)
    jspartan bench all --out DIR --quick    # CPU check of the suite: smallest sizes

Runs ``jspartan bench NAME --json`` for each of :data:`BENCHMARKS` in its own process
(a crash, an out-of-memory or an XLA flag of one benchmark does not touch the others;
the metrics benchmark pins its process to one core). Each finished benchmark is
written to ``DIR/parts/NAME.json`` at once (atomically; its stderr goes to
``DIR/parts/NAME.log``), so a run that is stopped resumes with the same command:
finished benchmarks are skipped, failed or missing ones are run. At the end ``DIR/bench.json`` (machine, jax version, commit, date and
every benchmark's figures) and ``DIR/bench.md`` (one table: benchmark, figure, value)
are written from the parts. Needs only an installed jspartan and a jax for the device,
e.g. ``pip install 'jspartan[cuda]'`` on a CUDA 12 machine.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable

from common.errors import UserError
from jspartan import files

__all__ = ["BENCHMARKS", "QUICK_ARGS", "add_arguments", "run", "run_suite", "markdown_table"]

BENCHMARKS = ("metrics", "mpc", "model", "train", "loop", "sim")

# ``--quick``: the smallest sizes on a CPU, to check the suite end to end (the figures are
# not comparable with a GPU run). ``loop`` runs without the model (oracle perception,
# kinematic physics: no render or perception stage), ``model`` without the backbone
# throughput and the training step.
QUICK_ARGS: dict[str, list[str]] = {
    "metrics": "--quick --fps 1,5".split(),
    "mpc": "--quick --batch 16 --osqp-problems 8 --repeats 1 --horizon 5 --iterations 20".split(),
    "model": "--quick --iters 2 --skip backbone,train".split(),
    "train": "--quick --steps 1".split(),
    "loop": "--quick --perception oracle --physics kinematic --reps 1".split(),
    "sim": "--quick --parts physics,render --envs 2 --steps 2 --substeps 1".split(),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="folder for bench.json, bench.md and parts/")
    p.add_argument("--quick", action="store_true", help="CPU check: smallest sizes")
    p.add_argument(
        "--only", default="", help=f"comma list of benchmarks to run ({','.join(BENCHMARKS)})"
    )
    p.add_argument("--redo", default="", help="comma list of finished benchmarks to run again")


def _names(spec: str, option: str) -> list[str]:
    names = [x.strip() for x in spec.split(",") if x.strip()]
    bad = [n for n in names if n not in BENCHMARKS]
    if bad:
        raise UserError(f"{option} {spec!r}: unknown {', '.join(bad)}; use {','.join(BENCHMARKS)}")
    return names


def _subprocess_runner(name: str, argv: list[str], log_path: str) -> tuple[dict | None, str]:
    """Runs ``jspartan bench NAME ARGV`` in a new process, its stderr (progress, warnings)
    to ``log_path``: (its JSON or None, error text)."""
    cmd = [sys.executable, "-m", "jspartan.cli", "bench", name, *argv]
    with open(log_path, "w", encoding="utf-8") as err:
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    if p.returncode == 0:
        result = _last_json(p.stdout)
        if result is not None:
            return result, ""
    with open(log_path, encoding="utf-8", errors="replace") as f:
        tail = f.read()[-2000:].strip()
    return None, f"exit {p.returncode}: {tail or 'no JSON on stdout'}"


def _last_json(text: str) -> dict | None:
    """The last JSON object printed (one line, or indented over several)."""
    lines = text.splitlines()
    for i in range(len(lines) - 1, -1, -1):
        if lines[i].startswith("{"):
            try:
                return json.loads("\n".join(lines[i:]))
            except json.JSONDecodeError:
                continue
    return None


def _commit() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def machine() -> dict:
    """Where the figures were measured (the default JAX device)."""
    import jax

    from jspartan.data.dataset import package_versions

    dev = jax.devices()[0]
    return {
        "device": str(dev.device_kind),
        "platform": dev.platform,
        "devices": jax.device_count(),
        "cpu": platform.processor() or platform.machine(),
        "versions": package_versions(),
        "commit": _commit(),
    }


def _flatten(x, prefix: str = ""):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _flatten(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(x, list | tuple) and any(isinstance(v, dict | list) for v in x):
        for i, v in enumerate(x):
            yield from _flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, x


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def markdown_table(summary: dict) -> str:
    """``bench.md``: the machine line, then one row per figure of every benchmark."""
    m = summary["machine"]
    jax_v = m["versions"].get("jax")
    head = [
        "# Benchmarks" + (" (quick CPU check)" if summary["quick"] else ""),
        "",
        f"{m['device']} ({m['platform']}, {m['devices']} device(s)), jax {jax_v}, "
        f"commit {m['commit']}, {summary['date']}; command `{summary['command']}`",
        "",
        "| benchmark | figure | value |",
        "|---|---|---|",
    ]
    rows = []
    for name, part in summary["benchmarks"].items():
        rows.append(f"| {name} | wall_s | {part['wall_s']:.4g} |")
        rows += [f"| {name} | {k} | {_fmt(v)} |" for k, v in _flatten(part["result"])]
    failed = [f"- {n}: not measured ({e.splitlines()[0] if e else 'failed'})"
              for n, e in summary["failed"].items()]  # fmt: skip
    return "\n".join(head + rows + ([""] + failed if failed else [])) + "\n"


def run_suite(
    out: str,
    names: list[str],
    quick: bool,
    redo: list[str] = (),
    runner: Callable[[str, list[str], str], tuple[dict | None, str]] = _subprocess_runner,
    log: Callable[[str], None] = print,
) -> dict:
    """Runs the benchmarks ``names`` not yet finished in ``out`` and writes the summary;
    returns it (``failed``: name -> error of the benchmarks that did not finish)."""
    parts_dir = os.path.join(out, "parts")
    files.check_output_dir(parts_dir, "--out")
    plan = {n: ["--json", *(QUICK_ARGS[n] if quick else [])] for n in names}
    done = {}
    for n, argv in plan.items():
        path = os.path.join(parts_dir, f"{n}.json")
        if os.path.exists(path) and n not in redo:
            with open(path, encoding="utf-8") as f:
                part = json.load(f)
            if part.get("argv") != argv:
                raise UserError(
                    f"--out '{out}': {n} was measured with {' '.join(part.get('argv', []))!r}, "
                    f"not {' '.join(argv)!r}: choose another --out or pass --redo {n}"
                )
            done[n] = part
    os.makedirs(parts_dir, exist_ok=True)
    files.remove_stale_temporaries(parts_dir)
    failed = {}
    for n, argv in plan.items():
        if n in done:
            log(f"{n}: finished before, kept ({os.path.join(parts_dir, n + '.json')})")
            continue
        log(f"{n}: jspartan bench {n} {' '.join(argv)}")
        t0 = time.perf_counter()
        result, err = runner(n, argv, os.path.join(parts_dir, f"{n}.log"))
        wall = time.perf_counter() - t0
        if result is None:
            failed[n] = err
            log(f"{n}: failed after {wall:.0f} s: {err.splitlines()[-1] if err else ''}")
            continue
        done[n] = {"name": n, "argv": argv, "wall_s": wall, "result": result}
        path = os.path.join(parts_dir, f"{n}.json")
        files.atomic_write_bytes(path, json.dumps(done[n], indent=1).encode())
        log(f"{n}: {wall:.0f} s")
    summary = {
        "quick": quick,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": "jspartan bench all --out DIR" + (" --quick" if quick else ""),
        "machine": machine(),
        "benchmarks": {n: done[n] for n in names if n in done},
        "failed": failed,
    }
    files.atomic_write_bytes(
        os.path.join(out, "bench.json"), json.dumps(summary, indent=1).encode()
    )
    files.atomic_write_bytes(os.path.join(out, "bench.md"), markdown_table(summary).encode())
    return summary


def run(args) -> int:
    names = _names(args.only, "--only") or list(BENCHMARKS)
    redo = _names(args.redo, "--redo")
    summary = run_suite(args.out, names, args.quick, redo)
    print(f"{os.path.join(args.out, 'bench.json')}, {os.path.join(args.out, 'bench.md')}")
    if summary["failed"]:
        print(f"failed: {', '.join(summary['failed'])} (re-run the command to retry them)")
        return 1
    return 0

"""The full-scale run on one GPU machine in one go: the bench suite, then every result.

Run from the repository root of a bare machine (Python 3.12, a CUDA JAX, no internet)::

    python3 tools/gpu_full_run.py start            # installs .whl/*.whl, starts in background
    python3 tools/gpu_full_run.py status           # progress: phase, stages done, log tails
    python3 tools/gpu_full_run.py status --every 60 --for 540   # the same each minute
    python3 tools/gpu_full_run.py pack --dest DIR  # results, tables, plots, bench, logs

``start`` installs the wheels carried in ``--wheels`` (default ``.whl/``) into ``--site``
(default ``/tmp/site``; skipped when none are there), checks that JAX sees an accelerator
(``--allow-cpu`` to go on without one), then detaches a driver (``setsid``, its own session,
so it outlives the shell) that runs, one after the other, with
``PYTHONPATH=SITE:REPO``:

1. ``python3 -m jspartan.cli bench all --out RES/bench``, alone on the card;
2. ``python3 -m jspartan.cli results --scale full --out RES/full``: ``--tasks spartan``
   then ``results --scale ship --out RES/ship`` on its dataset, beside ``--tasks
   saras,closed_loop`` (two processes on the card), then every task, which only adds the
   weights and the report over both.

Logs and the driver's ``status.json`` go to ``--res`` (default ``/tmp/res``). Both commands
resume, so ``start`` after a killed run carries on where it stopped; ``start`` refuses
while a driver is still running.

``pack`` writes at most 8 files, each at most 16 MiB, into ``--dest``: ``results.json``,
``tables.md``, ``full.tar.gz`` (``plots/``, ``stages/``, the run's small files),
``ship.tar.gz`` (the shipped networks' run: results, tables, weights), ``bench.json``,
``bench.md``, ``logs.tar.gz`` and ``pack.json`` (what was packed and what
was left out: a file past the size cap, the weights, the datasets and checkpoints).
"""

from __future__ import annotations

import argparse
import glob
import io
import json
import os
import shlex
import subprocess
import sys
import tarfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAX_FILES = 8
MAX_BYTES = 16 * 2**20
PHASES = ("bench", "full")
STATUS = "status.json"
# Small files of a results folder worth keeping beside plots/ and stages/.
RUN_FILES = ("run.json",)


class RunError(Exception):
    """A problem the user fixes: printed as one line, exit status 2."""


def commands(res: str) -> dict[str, list[list[list[str]]]]:
    """The driver's phases in order: each a list of steps run one after the other, each step
    a list of commands run at once (sharing the card).

    ``full`` runs the SPARTAN task, then the shipped networks (``--scale ship`` on its
    dataset), beside the SARAS and closed-loop tasks (two processes, ``MEM_FRACTION`` of the
    card's memory each), then a run of every task into the full run's folder, which skips their finished stages and writes the weights and the report over
    all of them (``training.results_cli.final_stage``).
    """
    cli = [sys.executable, "-m", "jspartan.cli"]
    full = os.path.join(res, "full")
    results = cli + ["results", "--scale", "full", "--out", full]
    # The shipped networks train on the full run's SPARTAN dataset once it exists.
    ship = cli + ["results", "--scale", "ship", "--out", os.path.join(res, "ship")]
    ship += ["--data", os.path.join(full, "spartan", "data")]
    spartan_then_ship = ["sh", "-c", f"{shlex.join(results + ['--tasks', 'spartan'])} && "
                         f"{shlex.join(ship)}"]  # fmt: skip
    return {
        "bench": [[cli + ["bench", "all", "--out", os.path.join(res, "bench")]]],
        "full": [
            [spartan_then_ship, results + ["--tasks", "saras,closed_loop"]],
            [results],
        ],
    }


MEM_FRACTION = "0.45"  # of the card, per process, when a step runs several at once


def run_env(site: str) -> dict:
    env = dict(os.environ)
    parts = [p for p in (site, REPO, env.get("PYTHONPATH", "")) if p]
    env["PYTHONPATH"] = os.pathsep.join(parts)
    env.setdefault("JSPARTAN_CACHE_DIR", os.path.join(os.path.dirname(site) or "/tmp", "xla"))
    return env


def read_status(res: str) -> dict:
    try:
        with open(os.path.join(res, STATUS)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def write_status(res: str, status: dict) -> None:
    tmp = os.path.join(res, STATUS + ".tmp")
    with open(tmp, "w") as f:
        json.dump(status, f, indent=1)
    os.replace(tmp, os.path.join(res, STATUS))


def alive(pid) -> bool:
    if not pid:
        return False
    try:
        os.kill(int(pid), 0)
    except (OSError, ValueError):
        return False
    return True


def install_wheels(wheels: str, site: str) -> int:
    """Installs every wheel of ``wheels`` into ``site`` (no index, no dependency
    resolution: the folder holds what the machine lacks); returns how many."""
    found = sorted(glob.glob(os.path.join(wheels, "*.whl")))
    if not found:
        return 0
    marker = os.path.join(site, ".installed.json")
    names = [os.path.basename(w) for w in found]
    try:
        with open(marker) as f:
            if json.load(f) == names:
                return len(found)
    except (OSError, ValueError):
        pass
    os.makedirs(site, exist_ok=True)
    cmd = [sys.executable, "-m", "pip", "install", "--no-index", "--no-deps", "--quiet"]
    p = subprocess.run(cmd + ["--target", site, *found])
    if p.returncode != 0:
        raise RunError(f"pip could not install the wheels of {wheels} into {site}: see above")
    with open(marker, "w") as f:
        json.dump(names, f)
    return len(found)


def accelerator(env: dict) -> str:
    """JAX's default backend and first device as this run's PYTHONPATH sees them."""
    code = "import jax; d = jax.devices()[0]; print(jax.default_backend(), d.device_kind)"
    p = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=REPO
    )
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
        raise RunError(f"JAX does not start with PYTHONPATH={env['PYTHONPATH']}: {tail}")
    return p.stdout.strip().splitlines()[-1]


def start(args) -> int:
    phases = [p for p in args.phases.split(",") if p]
    if not phases or set(phases) - set(PHASES):
        raise RunError(f"--phases {args.phases!r}: use a comma list of {','.join(PHASES)}")
    os.makedirs(args.res, exist_ok=True)
    st = read_status(args.res)
    if alive(st.get("driver_pid")) and st.get("phase") not in ("done", "failed"):
        raise RunError(
            f"a run is still going (driver pid {st['driver_pid']}, phase {st.get('phase')}): "
            f"`{sys.argv[0]} status`, or kill that pid first"
        )
    n = 0 if args.skip_install else install_wheels(args.wheels, args.site)
    env = run_env(args.site)
    device = accelerator(env)
    if device.split()[0] == "cpu" and not args.allow_cpu:
        raise RunError(
            f"JAX sees no accelerator ({device}): check the CUDA install, or pass --allow-cpu"
        )
    log = open(os.path.join(args.res, "driver.log"), "ab")
    cmd = [sys.executable, os.path.abspath(__file__), "drive", "--res", args.res]
    cmd += ["--site", args.site, "--phases", ",".join(phases)]
    p = subprocess.Popen(
        cmd, cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
        start_new_session=True,
    )  # fmt: skip
    write_status(args.res, {"phase": "starting", "driver_pid": p.pid, "device": device})
    print(f"started driver pid {p.pid} on {device} ({n} wheels in {args.site}); logs in {args.res}")
    return 0


def drive(args) -> int:
    """The detached driver: each phase in turn, its output in RES/<phase>.log."""
    env = run_env(args.site)
    cmds = commands(args.res)
    st = read_status(args.res)
    st.update(driver_pid=os.getpid(), started=time.strftime("%Y-%m-%d %H:%M:%S"), phases={})
    for phase in [p for p in args.phases.split(",") if p]:
        st["phase"] = phase
        write_status(args.res, st)
        t0 = time.time()
        rc = 0
        with open(os.path.join(args.res, f"{phase}.log"), "ab") as log:
            for step in cmds[phase]:
                step_env = dict(env)
                if len(step) > 1:
                    step_env["XLA_PYTHON_CLIENT_MEM_FRACTION"] = MEM_FRACTION
                procs = [
                    subprocess.Popen(c, cwd=REPO, env=step_env, stdout=log, stderr=log)
                    for c in step
                ]
                rc = max(p.wait() for p in procs)
                if rc != 0:
                    break
        st["phases"][phase] = {"rc": rc, "wall_s": round(time.time() - t0, 1)}
        write_status(args.res, st)
    failed = [p for p, r in st["phases"].items() if r["rc"] != 0]
    st["phase"] = "failed" if failed else "done"
    write_status(args.res, st)
    return 1 if failed else 0


def _tail(path: str, lines: int) -> list[str]:
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 64 * 1024))
            text = f.read().decode(errors="replace").replace("\r", "\n")
    except OSError:
        return []
    return [x for x in text.splitlines() if x.strip()][-lines:]


def status(args) -> int:
    """Prints the run's progress; with ``--every S``, again every S seconds until the driver
    has finished or ``--for`` seconds have passed."""
    t_end = time.time() + args.for_s
    while True:
        show(args)
        st = read_status(args.res)
        if args.every <= 0 or st.get("phase") in ("done", "failed") or time.time() >= t_end:
            return 0
        time.sleep(min(args.every, max(0.0, t_end - time.time())))


def show(args) -> None:
    st = read_status(args.res)
    if not st:
        raise RunError(f"no run in {args.res}: `{sys.argv[0]} start` first")
    running = alive(st.get("driver_pid"))
    print(f"phase {st.get('phase')} (driver {'running' if running else 'not running'}), "
          f"device {st.get('device')}")  # fmt: skip
    for phase, r in st.get("phases", {}).items():
        print(f"  {phase}: rc {r['rc']}, {r['wall_s']:.0f} s")
    parts = sorted(glob.glob(os.path.join(args.res, "bench", "parts", "*.json")))
    if parts:
        print("  bench parts done: " + ", ".join(os.path.basename(p)[:-5] for p in parts))
    total = 0.0
    for path in sorted(
        glob.glob(os.path.join(args.res, "full", "stages", "*.json")), key=os.path.getmtime
    ):
        try:
            with open(path) as f:
                s = json.load(f)
        except (OSError, ValueError):
            continue
        secs = float(s.get("seconds") or 0.0)
        total += secs
        print(f"  stage {os.path.basename(path)[:-5]}: {secs:.0f} s")
    if total:
        print(f"  stages so far: {total / 60:.1f} min")
    for phase in PHASES:
        tail = _tail(os.path.join(args.res, f"{phase}.log"), args.lines)
        if tail:
            print(f"--- {phase}.log (last {len(tail)} lines)")
            print("\n".join(tail))
    sys.stdout.flush()


def _tar(members: list[tuple[str, str]]) -> bytes:
    """A gzip tar of (path on disk, name in the archive), in that order."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for path, name in members:
            tar.add(path, arcname=name)
    return buf.getvalue()


def pack(args) -> int:
    """Up to MAX_FILES files of at most MAX_BYTES each into ``args.dest``."""
    res, dest = args.res, args.dest
    full, bench = os.path.join(res, "full"), os.path.join(res, "bench")
    os.makedirs(dest, exist_ok=True)
    outputs: dict[str, bytes] = {}
    missing, left_out = [], []

    def take(name, path):
        if os.path.isfile(path):
            with open(path, "rb") as f:
                outputs[name] = f.read()
        else:
            missing.append(os.path.relpath(path, res))

    take("results.json", os.path.join(full, "results.json"))
    take("tables.md", os.path.join(full, "tables.md"))
    members = []
    for sub in ("plots", "stages"):
        if os.path.isdir(os.path.join(full, sub)):
            members.append((os.path.join(full, sub), sub))
        else:
            missing.append(f"full/{sub}")
    members += [
        (os.path.join(full, n), n) for n in RUN_FILES if os.path.isfile(os.path.join(full, n))
    ]
    for sub in ("weights", "spartan", "saras"):
        if os.path.exists(os.path.join(full, sub)):
            left_out.append(f"full/{sub} (weights, datasets and checkpoints: too large)")
    if members:
        outputs["full.tar.gz"] = _tar(members)
    ship = os.path.join(res, "ship")
    ship_files = [
        (os.path.join(ship, n), n)
        for n in ("results.json", "tables.md")
        if os.path.isfile(os.path.join(ship, n))
    ]
    ship_files += [
        (p, os.path.join("weights", os.path.basename(p)))
        for p in sorted(glob.glob(os.path.join(ship, "weights", "*")))
    ]
    if ship_files:
        outputs["ship.tar.gz"] = _tar(ship_files)
    else:
        missing.append("ship")
    take("bench.json", os.path.join(bench, "bench.json"))
    take("bench.md", os.path.join(bench, "bench.md"))
    logs = [(p, os.path.basename(p)) for p in sorted(glob.glob(os.path.join(res, "*.log")))]
    logs += (
        [(os.path.join(res, STATUS), STATUS)] if os.path.isfile(os.path.join(res, STATUS)) else []
    )
    if logs:
        outputs["logs.tar.gz"] = _tar(logs)
    for name in list(outputs):
        if len(outputs[name]) > MAX_BYTES:
            left_out.append(f"{name} ({len(outputs[name])} bytes > {MAX_BYTES})")
            del outputs[name]
    manifest = {
        "packed": {n: len(b) for n, b in outputs.items()},
        "missing": missing,
        "left_out": left_out,
        "status": read_status(res),
    }
    outputs["pack.json"] = json.dumps(manifest, indent=1).encode()
    assert len(outputs) <= MAX_FILES
    for name, data in outputs.items():
        with open(os.path.join(dest, name), "wb") as f:
            f.write(data)
    print(json.dumps({k: manifest[k] for k in ("packed", "missing", "left_out")}))
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gpu_full_run", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="mode", required=True)
    for name in ("start", "drive", "status", "pack"):
        q = sub.add_parser(name)
        q.add_argument("--res", default="/tmp/res", help="logs, status and results folder")
        if name in ("start", "drive"):
            q.add_argument("--site", default="/tmp/site", help="where the wheels are installed")
            q.add_argument("--phases", default=",".join(PHASES), help="comma list: bench,full")
        if name == "start":
            q.add_argument("--wheels", default=os.path.join(REPO, ".whl"))
            q.add_argument("--skip-install", action="store_true")
            q.add_argument("--allow-cpu", action="store_true", help="go on without a GPU")
        if name == "status":
            q.add_argument("--lines", type=int, default=8, help="log lines to show per phase")
            q.add_argument(
                "--every", type=float, default=0, help="seconds between reports (0: once)"
            )
            q.add_argument("--for", dest="for_s", type=float, default=540, help="stop after (s)")
        if name == "pack":
            q.add_argument("--dest", required=True, help="folder for the packed files ($OUT)")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return {"start": start, "drive": drive, "status": status, "pack": pack}[args.mode](args)
    except RunError as e:
        print(f"gpu_full_run: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

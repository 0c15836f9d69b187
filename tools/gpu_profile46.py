"""Where the dataset's 46-scene control tick spends its time (a GPU tool).

Times, at the dataset's batch (46 scenes, vmapped, jitted, median of repeats, synchronised),
in this order (each compiles its own program: 25-75 s apiece with the unrolled solver on a
GPU, so the costly ones come last and a JSON line is printed after each):
  tick      a rollout tick: operator + ``env.step`` + phase check      per physics step
  physics   one ``mjx.step`` (the env's solver mode)                     per physics step
  step      ``env.step``: 50 substeps with tool placement, carry, guard  (``--step-variants``)
  noguard   ``env.step`` of an env built with ``guard=False`` (no velocity cap or restart)  (same)
then profiles a few ticks (``jax.profiler``, perfetto trace) and sums the GPU kernels per
physics step: launches, busy time, the largest kernels (trace under /tmp/trace46). The last
line is everything as one JSON object; with ``--out DIR`` also written to DIR/profile46.json.

  python3 tools/gpu_profile46.py [--out DIR] [--envs 46] [--ticks 4] [--step-variants] [--no-trace]
"""

from __future__ import annotations

import argparse
import glob
import gzip
import json
import os

import jax
import jax.numpy as jnp

from jspartan.bench.timing import timed


def _trace_summary(log_dir, n_phys_steps):
    files = glob.glob(os.path.join(log_dir, "**", "*.trace.json.gz"), recursive=True)
    files += glob.glob(os.path.join(log_dir, "**", "perfetto_trace.json.gz"), recursive=True)
    if not files:
        return {"trace": "no trace file found"}
    with gzip.open(files[0], "rt") as f:
        tr = json.load(f)
    events = tr["traceEvents"] if isinstance(tr, dict) else tr
    pname = {
        e["pid"]: e.get("args", {}).get("name", "")
        for e in events
        if e.get("ph") == "M" and e.get("name") == "process_name"
    }
    gpu_pids = {p for p, n in pname.items() if "GPU" in n or "gpu" in n or "/device:" in n}
    kern = [e for e in events if e.get("ph") == "X" and e.get("pid") in gpu_pids]
    by_name: dict = {}
    for e in kern:
        d = by_name.setdefault(e["name"][:80], [0, 0.0])
        d[0] += 1
        d[1] += float(e.get("dur", 0.0))
    busy = sum(float(e.get("dur", 0.0)) for e in kern)
    span = (
        (max(e["ts"] + e.get("dur", 0) for e in kern) - min(e["ts"] for e in kern)) if kern else 0
    )
    top = sorted(by_name.items(), key=lambda kv: -kv[1][1])[:25]
    return {
        "trace_file": os.path.relpath(files[0], log_dir),
        "gpu_processes": sorted(pname[p] for p in gpu_pids),
        "kernels_per_phys_step": len(kern) / n_phys_steps,
        "gpu_busy_us_per_phys_step": busy / n_phys_steps,
        "gpu_span_us_per_phys_step": span / n_phys_steps,
        "top_kernels": [
            {"name": n, "count_per_step": c / n_phys_steps, "us_per_step": t / n_phys_steps}
            for n, (c, t) in top
        ],
    }


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--envs", type=int, default=46)
    p.add_argument("--ticks", type=int, default=4)
    p.add_argument("--solver", default="auto")
    p.add_argument("--out", default=None)
    p.add_argument("--no-trace", action="store_true")
    p.add_argument("--step-variants", action="store_true", help="also time env.step, unguarded")
    a = p.parse_args()

    import sims.env as E
    from sims.rollout import rollout_init, rollout_segment
    from sims.users import sample_users

    env = E.PegRingEnv("spartan", solver=E.solver_mode(a.solver))
    n, sub = a.envs, env.substeps
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    users = sample_users(jax.random.PRNGKey(1), n)
    carry, tick_keys = jax.jit(jax.vmap(lambda k: rollout_init(env, k, 6 * a.ticks)))(keys)
    # Advance 5 calls so that the hands are moving and rings are held (a representative tick);
    # one program (``a.ticks`` ticks) for the advance, the timing and the trace.
    seg = jax.jit(jax.vmap(lambda u, c, k: rollout_segment(env, u, c, k)))
    for i in range(5):
        carry, _ = seg(users, carry, tick_keys[:, i * a.ticks : (i + 1) * a.ticks])
    jax.block_until_ready(carry)
    state = carry[0]
    ticks = tick_keys[:, 5 * a.ticks :]
    action = jnp.zeros((n, 2, 5)).at[:, :, 4].set(1.0)
    n_phys = 100

    @jax.jit
    def physics(data):
        return jax.vmap(
            lambda d: jax.lax.scan(lambda d, _: (env.physics_step(d), None), d, None, n_phys)[0]
        )(data)

    bare = E.PegRingEnv("spartan", solver=env.solver, guard=False)

    def steps(k_ticks, e=env):
        @jax.jit
        def f(s, act):
            def body(s, _):
                return jax.vmap(e.step)(s, act), None

            return jax.lax.scan(body, s, None, k_ticks)[0]

        return f

    out = {
        "device": str(jax.devices()[0].device_kind),
        "jax": jax.__version__,
        "envs": n,
        "solver": env.solver,
    }
    t = timed(seg, users, carry, ticks[:, : a.ticks], reps=5).median
    out["tick_ms_per_phys_step"] = 1e3 * t / (a.ticks * sub)
    print(json.dumps(out), flush=True)
    t = timed(physics, state.data, reps=5).median
    out["physics_ms_per_step"] = 1e3 * t / n_phys
    print(json.dumps(out), flush=True)
    if a.step_variants:
        t = timed(steps(2), state, action, reps=5).median
        out["env_step_ms_per_phys_step"] = 1e3 * t / (2 * sub)
        t = timed(steps(2, bare), state, action, reps=5).median
        out["env_step_noguard_ms_per_phys_step"] = 1e3 * t / (2 * sub)
        print(json.dumps(out), flush=True)

    if not a.no_trace:
        log_dir = "/tmp/trace46"
        try:
            jax.block_until_ready(seg(users, carry, ticks[:, : a.ticks]))
            with jax.profiler.trace(log_dir, create_perfetto_trace=True):
                jax.block_until_ready(seg(users, carry, ticks[:, : a.ticks]))
            out.update(_trace_summary(log_dir, a.ticks * sub))
        except Exception as e:  # the timings above stand without the profile
            out["trace_error"] = f"{type(e).__name__}: {e}"[:400]
    text = json.dumps(out)
    print(text)
    if a.out:
        with open(os.path.join(a.out, "profile46.json"), "w") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()

"""``jspartan bench mpc``: the batched MPC against OSQP on the same problems.

Problems: random convex instances (``mpc.reference.random_problems``: squared
objective, per-axis velocity box so that OSQP solves the same QP, capsule
constraints linearised into half-spaces; p = 10 by default). Figures:

* ``jax_batch_us_per_problem``: one jitted, vmapped call over ``--batch``
  problems on the CPU (batch-minor kernel, in sequential groups of
  ``--chunk`` problems so the iterates stay in L2), divided by the batch size;
* ``osqp_us_per_problem``: OSQP (set up once, then per problem ``update`` +
  warm-started ``solve``, eps_abs = eps_rel = ``--osqp-eps``), one by one;
* ``speedup_vs_osqp``: their ratio;
* ``jax_vmap_us_per_problem``: the same through ``jax.vmap(mpc.solve_convex)``
  (batch-major layout; the batched figure uses the batch-minor kernel);
* ``objective_gap`` (max relative) and ``max_constraint_violation`` of the JAX
  plans against the reference (``reference_solver``: Clarabel, interior point, not
  timed; OSQP at eps 1e-9 if Clarabel is missing; ``reference_unsolved`` problems
  where it did not converge are left out);
* ``cpu_solve_us``: latency of one jitted single-problem convex solve, and
  ``cpu_full_solve_us`` of one ``mpc.solve`` tick (waypoint, capsules,
  relinearisation, safety filter);
* ``cpu_warm_solve_us``: latency of one warm-started solve (``--warm-iterations``)
  along a closed-loop sequence of related problems (the state advances by the
  previous plan's first step; warm start = that plan and its multipliers
  shifted by one), with ``warm_objective_gap``/``warm_max_violation`` of every
  solve of the sequence against the reference;
* ``gpu_batch_ms``: the batched call on the first GPU, when there is one
  (the whole batch at once, no groups); ``gpu_unroll_ms`` the same call per
  loop unroll factor (``--gpu-unroll``) and ``gpu_pallas_ms`` as one Pallas
  kernel (``mpc.pallas_admm``, ``--gpu-pallas`` settings), each with the
  largest difference of its plans from those of the batched call (``--unroll``)
  in units of the speed limits and its ``*_accuracy`` (objective gap, violation)
  against the reference; ``gpu_batch_ms_best``/``gpu_batch_best``: the fastest.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jspartan.bench.timing import timed
from mpc.admm import admm_convex_batched

__all__ = ["add_arguments", "run", "bench"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="smaller run (< 1 min on CPU)")
    parser.add_argument("--batch", type=int, default=4096, help="problems per vmapped call")
    parser.add_argument("--horizon", type=int, default=10, help="horizon p")
    parser.add_argument("--iterations", type=int, default=200, help="solver iterations")
    parser.add_argument("--osqp-problems", type=int, default=None, help="OSQP solves timed")
    parser.add_argument("--osqp-eps", type=float, default=1e-5, help="OSQP eps_abs = eps_rel")
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats")
    parser.add_argument(
        "--chunk",
        type=int,
        default=128,
        help="CPU batched call: problems per sequential group (cache-sized)",
    )
    parser.add_argument(
        "--warm-iterations",
        type=int,
        default=40,
        help="iterations of each warm-started solve of the closed-loop sequence",
    )
    parser.add_argument(
        "--unroll",
        type=int,
        default=1,
        help="solver iterations per compiled loop step of the JAX solves (MPCConfig.unroll)",
    )
    parser.add_argument(
        "--gpu-unroll",
        default="1,10",
        help="GPU batched call: comma-separated loop unroll factors to time (MPCConfig.unroll)",
    )
    parser.add_argument(
        "--gpu-pallas",
        default="32x1x1,64x2x1,128x4x1",
        help="GPU: Pallas kernel settings to time, BLOCKxWARPSxUNROLL, comma-separated",
    )
    parser.add_argument("--seed", type=int, default=0)


def _unroll_variants(spec, compiled):
    """``compiled``: the batched call at ``cfg.unroll``, reused (no second compile)."""

    def variants(cfg, prm):
        for k in sorted({int(x) for x in str(spec).split(",") if x.strip()}):
            c = cfg.replace(unroll=k)
            yield (
                str(k),
                compiled
                if k == cfg.unroll
                else jax.jit(lambda *a, c=c: admm_convex_batched(c, prm, *a)),
            )

    return variants


def _pallas_variants(spec):
    from mpc.pallas_admm import admm_convex_batched_pallas

    def variants(cfg, prm):
        for s in str(spec).split(","):
            if not s.strip():
                continue
            blk, warps, unroll = (int(x) for x in s.split("x"))
            kw = dict(block=blk, num_warps=warps, unroll=unroll)
            yield (
                s.strip(),
                jax.jit(lambda *a, kw=kw: admm_convex_batched_pallas(cfg, prm, *a, **kw)),
            )

    return variants


def _reference_solver(ref, data):
    """(name, solve(d) -> (u, ok)): Clarabel (interior point, a dependency) when importable,
    else OSQP at eps 1e-9 with polishing, retried cold with more iterations when it does
    not report "solved". ``ok`` is False where the reference did not converge; those
    problems are counted, not compared."""
    try:
        import clarabel  # noqa: F401

        def solve(d):
            u, status = ref.solve_clarabel(d)
            return u, status == "Solved"

        return "clarabel", solve
    except ImportError:
        tight = ref.OSQPSolver(data, eps=1e-9, polish=True)

        def solve(d):
            u, status = tight.solve(d)
            if status != "solved":
                cold = ref.OSQPSolver(d, eps=1e-9, polish=True, warm_start=False, max_iter=200000)
                u, status = cold.solve(d)
            return u, status == "solved"

        return "osqp-polished-1e-9", solve


def bench(args) -> dict:
    from mpc import reference as ref
    from mpc.qp import halfspace_violation, solve_convex
    from mpc.solver import init, solve
    from mpc.types import MPCConfig

    if min(args.batch, args.horizon, args.iterations, args.unroll) < 1:
        from common.errors import UserError

        raise UserError("--batch, --horizon, --iterations and --unroll must be >= 1")
    repeats = args.repeats or (3 if args.quick else 10)
    n_osqp = min(args.osqp_problems or (512 if args.quick else args.batch), args.batch)
    cfg = MPCConfig(
        horizon=args.horizon, iterations=args.iterations, objective="squared",
        velocity_norm="inf", relinearize=False, waypoints=False, unroll=args.unroll,
    )  # fmt: skip
    prm = cfg.params()
    pr = ref.random_problems(args.seed, cfg, prm, args.batch)
    keys = ("x0", "x_w", "alpha", "normals", "offsets")
    cpu = jax.devices("cpu")[0]
    one = lambda x0, xw, a, n, b: solve_convex(cfg, prm, x0, xw, a, n, b)[0]
    batched = jax.jit(lambda *a: admm_convex_batched(cfg, prm, *a, chunk=args.chunk))
    batched_gpu = jax.jit(lambda *a: admm_convex_batched(cfg, prm, *a))
    vmapped = jax.jit(jax.vmap(one))
    data_cpu = [jax.device_put(jnp.asarray(pr[k]), cpu) for k in keys]
    t_batch = timed(lambda: batched(*data_cpu).block_until_ready(), reps=repeats).median
    t_vmap = timed(lambda: vmapped(*data_cpu).block_until_ready(), reps=repeats).median
    u_jax = np.asarray(batched(*data_cpu))

    single = jax.jit(one)
    d0 = [jax.device_put(a[0], cpu) for a in data_cpu]
    t_single = timed(lambda: single(*d0).block_until_ready(), reps=50 if args.quick else 200).median

    # Closed-loop sequence: each problem starts where the previous plan's first
    # step led, warm-started from that plan and its multipliers shifted by one.
    warm_cfg = cfg.replace(iterations=args.warm_iterations)
    shift = lambda a: jnp.concatenate([a[1:], a[-1:]], axis=0)
    warm = jax.jit(lambda x0, xw, a, n, b, u, y: solve_convex(warm_cfg, prm, x0, xw, a, n, b, u, y))
    x_t, u_prev, y_prev = d0[0], *solve_convex(cfg, prm, *d0)
    seq, t_seq = [], []
    for _ in range(20 if args.quick else 50):
        x_t = x_t + cfg.dt * u_prev[0]
        args_t = (x_t, d0[1], d0[2], d0[3], d0[4], shift(u_prev), shift(y_prev))
        t_seq.append(timed(lambda a=args_t: warm(*a)[0].block_until_ready(), reps=5).median)
        u_prev, y_prev = warm(*args_t)
        seq.append((np.asarray(x_t), np.asarray(u_prev)))

    full_cfg = MPCConfig(horizon=args.horizon, iterations=args.iterations, unroll=args.unroll)
    state = init(full_cfg, d0[0])
    obstacle = jnp.array([[0.05, 0.05, 0.1], [0.0, 0.01, 0.0]])
    full = jax.jit(lambda s, x, g, a: solve(full_cfg, s, x, g, a, obstacle, jnp.zeros(3) + 0.1))
    fargs = (state, d0[0], d0[1], d0[2])
    t_full = timed(
        lambda: full(*fargs)[1].block_until_ready(), reps=50 if args.quick else 200
    ).median

    # OSQP: one by one, warm-started, timed; then tight reference solutions.
    datas = [ref.qp_data(cfg, prm, *[pr[k][i] for k in keys]) for i in range(args.batch)]
    osqp = ref.OSQPSolver(datas[0], eps=args.osqp_eps)
    t0 = time.perf_counter()
    u_osqp = [osqp.solve(d)[0] for d in datas[:n_osqp]]
    t_osqp = (time.perf_counter() - t0) / n_osqp
    n_ref = min(64 if args.quick else 256, n_osqp)
    reference, ref_solve = _reference_solver(ref, datas[0])
    refs = []  # (index, data, reference objective) of the first n_ref problems it solved
    for i in range(n_ref):
        u_ref, ok = ref_solve(datas[i])
        if ok:
            refs.append((i, datas[i], ref.qp_objective(datas[i], u_ref)))

    def accuracy(u):
        """Per problem: relative objective gap, half-space and velocity-bound violations."""
        gaps, viols, vviols = [], [], []
        for i, d, f_ref in refs:
            gaps.append(abs(ref.qp_objective(d, u[i]) - f_ref) / max(abs(f_ref), 1e-12))
            viols.append(float(halfspace_violation(
                jnp.asarray(pr["x0"][i]), jnp.asarray(u[i]), cfg.dt,
                jnp.asarray(pr["normals"][i]), jnp.asarray(pr["offsets"][i]),
            )))  # fmt: skip
            vviols.append(float(np.max(np.abs(u[i]) - d.alpha * d.vmax)))
        return np.asarray(gaps), np.asarray(viols), np.asarray(vviols)

    def accuracy_summary(u) -> dict:
        g, v, vv = accuracy(u)
        return {
            "objective_gap": float(np.max(g)),
            "max_constraint_violation": float(max(np.max(v), np.max(vv), 0.0)),
        }

    gaps, viols, vviols = accuracy(u_jax)
    ogaps = accuracy(u_osqp)[0]
    wgaps, wviols = [], []
    for x_t, u_t in seq:
        d = ref.qp_data(cfg, prm, x_t, *[pr[k][0] for k in keys[1:]])
        f_ref = ref.qp_objective(d, ref_solve(d)[0])
        wgaps.append(abs(ref.qp_objective(d, u_t) - f_ref) / max(abs(f_ref), 1e-12))
        wviols.append(float(halfspace_violation(
            jnp.asarray(x_t), jnp.asarray(u_t), cfg.dt,
            jnp.asarray(pr["normals"][0]), jnp.asarray(pr["offsets"][0]),
        )))  # fmt: skip
    out = {
        "target": "mpc",
        "card": platform.processor() or platform.machine(),
        "jax": jax.__version__,
        "batch": args.batch,
        "horizon": args.horizon,
        "iterations": args.iterations,
        "unroll": args.unroll,
        "chunk": args.chunk,
        "jax_batch_us_per_problem": t_batch / args.batch * 1e6,
        "jax_vmap_us_per_problem": t_vmap / args.batch * 1e6,
        "osqp_us_per_problem": t_osqp * 1e6,
        "osqp_problems": n_osqp,
        "osqp_eps": args.osqp_eps,
        "speedup_vs_osqp": t_osqp / (t_batch / args.batch),
        "objective_gap": float(np.max(gaps)),
        "objective_gap_median": float(np.median(gaps)),
        "osqp_objective_gap": float(np.max(ogaps)),
        "max_constraint_violation": float(max(np.max(viols), max(np.max(vviols), 0.0))),
        "max_halfspace_violation_m": float(np.max(viols)),
        "max_velocity_violation_mps": float(max(np.max(vviols), 0.0)),
        "cpu_solve_us": t_single * 1e6,
        "osqp_single_us": t_osqp * 1e6,
        "cpu_full_solve_us": t_full * 1e6,
        "cpu_warm_solve_us": float(np.median(t_seq)) * 1e6,
        "warm_iterations": args.warm_iterations,
        "warm_sequence": len(seq),
        "warm_objective_gap": float(np.max(wgaps)),
        "warm_max_violation": float(np.max(wviols)),
        "reference_problems": len(refs),
        "reference_unsolved": n_ref - len(refs),
        "reference_solver": reference,
    }
    gpus = [d for d in jax.devices() if d.platform == "gpu"]
    if gpus:
        data_gpu = [jax.device_put(a, gpus[0]) for a in data_cpu]
        t_gpu = timed(lambda: batched_gpu(*data_gpu).block_until_ready(), reps=repeats * 3).median
        out["gpu_batch_ms"] = t_gpu * 1e3
        print(f"gpu_batch_ms {out['gpu_batch_ms']}", file=sys.stderr)
        out["gpu"] = gpus[0].device_kind
        # The same iteration with the loop unrolled (fewer loop steps, each a host round trip),
        # and as one Pallas kernel (mpc.pallas_admm) per (block, warps, unroll) setting.
        u_gpu = np.asarray(batched_gpu(*data_gpu))
        out["gpu_batch_accuracy"] = accuracy_summary(u_gpu)
        scale = np.asarray(jnp.stack([prm.u_max] * 3 + [prm.rot_max]))

        def measure(fn):
            ms = timed(lambda: fn(*data_gpu).block_until_ready(), reps=repeats * 3).median * 1e3
            u = np.asarray(fn(*data_gpu))
            return ms, float(np.max(np.abs(u - u_gpu) / scale)), accuracy_summary(u)

        for key, variants in (
            ("gpu_unroll", _unroll_variants(args.gpu_unroll, batched_gpu)),
            ("gpu_pallas", _pallas_variants(args.gpu_pallas)),
        ):
            ms, diffs, acc = {}, {}, {}
            for name, fn in variants(cfg, prm):
                try:
                    ms[name], diffs[name], acc[name] = measure(fn)
                except Exception as e:  # a variant that does not lower: report, keep the rest
                    diffs[name] = f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
                # As they come (stderr), in case a later variant's compile outlives the run.
                print(
                    f"{key} {name}: {ms.get(name)} ms, diff {diffs[name]}, {acc.get(name)}",
                    file=sys.stderr,
                )
            out[key + "_ms"], out[key + "_max_scaled_diff"] = ms, diffs
            out[key + "_accuracy"] = acc  # against the reference, as for the CPU plans
        best = {
            **out["gpu_unroll_ms"],
            **{"pallas " + k: v for k, v in out["gpu_pallas_ms"].items()},
        }
        if best:
            out["gpu_batch_ms_best"] = min(best.values())
            out["gpu_batch_best"] = min(best, key=best.get)
    return out


def run(args) -> int:
    out = bench(args)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for k, v in out.items():
            print(f"{k:28s} {v}")
    return 0

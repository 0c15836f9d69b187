"""``jspartan bench sim``: physics env-steps/s, full-rollout speed, render frames/s.

Figures (all from one run, same device):
- ``physics_steps_per_s``: ``mjx.step`` of the full scene (4 rings, 8 pegs, two
  instruments, all contacts of the model) in a ``lax.scan``, vmapped over
  ``--envs`` scenes (CPU: chunks of 16, as larger MJX batches deadlock there,
  docs/bench/sim.md), counted as
  scenes x steps / wall second.
- ``rollout_sim_s_per_wall_s``: complete episodes (operator + env + labels,
  ``sims.rollout.rollout``) vmapped over ``--rollout-envs`` scenes: simulated
  seconds of all scenes per wall second, and the implied physics steps/s.
- ``render_fps``: ``sims.render.bench_render`` at 64x64 and 128x128.
- ``generate_<mjx|mujoco>_sim_s_per_wall_s``: the dataset generator's chunk runner
  (:func:`sims.spartan_task.make_chunk_runner`, default config) on ``--rollout-envs``
  episodes of ``--rollout-s`` simulated seconds with each physics path (``sim.physics``),
  second call timed, and their ratio ``generate_mujoco_over_mjx`` (same run).
Compile time is excluded (one warm-up call) and reported separately.
"""

from __future__ import annotations

import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from common.errors import UserError
from jspartan.bench.timing import timed
from sims import layout as L
from sims import render as RD
from sims.env import PegRingEnv, solver_mode
from sims.rollout import initial_rings, rollout
from sims.users import sample_users


def add_arguments(p):
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true", help="small sizes (CPU, under a minute)")
    p.add_argument("--envs", type=int, default=None, help="scenes for the physics figure")
    p.add_argument("--steps", type=int, default=None, help="physics steps per timed call")
    p.add_argument("--rollout-envs", type=int, default=None)
    p.add_argument("--rollout-s", type=float, default=None, help="simulated seconds per rollout")
    p.add_argument("--substeps", type=int, default=50)
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="MuJoCo option for this bench, e.g. iterations=2 (repeatable)",
    )
    p.add_argument(
        "--solver",
        default="auto",
        help="MJX's solver loops: loops, unrolled, scanned, or auto (the datasets' default: "
        "unrolled on an accelerator, loops on CPU; sims.env.solver_mode)",
    )
    p.add_argument(
        "--scene-xml",
        default=None,
        metavar="FILE",
        help="step this MJCF instead of the task's asset (same body and joint names)",
    )
    p.add_argument(
        "--parts",
        default="physics,rollout,render",
        help="comma-separated parts to run (physics, rollout, render, generate)",
    )


def bench_physics(env: PegRingEnv, n_envs: int, n_steps: int, chunk: int):
    keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
    pos, yaw = jax.vmap(initial_rings)(keys)
    states = jax.vmap(env.reset)(pos, yaw)
    data = states.data

    def run(d):
        return jax.lax.scan(lambda d, _: (env.physics_step(d), None), d, None, length=n_steps)[0]

    if n_envs > chunk:  # lax.map over vmapped chunks (CPU deadlock workaround)
        data = jax.tree_util.tree_map(
            lambda x: x.reshape((n_envs // chunk, chunk) + x.shape[1:]), data
        )
        fn = jax.jit(lambda d: jax.lax.map(jax.vmap(run), d))
    else:
        fn = jax.jit(jax.vmap(run))
    t = timed(fn, data, reps=3)
    dt, comp = t.median, t.first_s
    impl = states.data._impl  # MJX's JAX data: static contact and constraint-row counts
    return {
        "physics_steps_per_s": n_envs * n_steps / dt,
        "physics_contacts": int(impl.ncon),
        "physics_constraint_rows": int(impl.nefc),
        "physics_envs": n_envs,
        "physics_steps": n_steps,
        "physics_compile_s": comp,
    }


def bench_rollout(env: PegRingEnv, n_envs: int, sim_s: float):
    n_ticks = int(round(sim_s / env.ctrl_dt))
    users = sample_users(jax.random.PRNGKey(1), n_envs)
    keys = jax.random.split(jax.random.PRNGKey(2), n_envs)
    fn = jax.jit(jax.vmap(lambda u, k: rollout(env, u, k, n_ticks)[0].phase))
    t = timed(fn, users, keys, reps=2)
    dt, comp = t.median, t.first_s
    sim_total = n_envs * n_ticks * env.ctrl_dt
    return {
        "rollout_sim_s_per_wall_s": sim_total / dt,
        "rollout_physics_steps_per_s": n_envs * n_ticks * env.substeps / dt,
        "rollout_envs": n_envs,
        "rollout_sim_s": sim_s,
        "rollout_compile_s": comp,
    }


def bench_generate(n_envs: int, sim_s: float, physics=("mjx", "mujoco")):
    from jspartan.config import load_config
    from sims import spartan_task

    out = {"generate_envs": n_envs, "generate_sim_s": sim_s}
    for p in physics:
        cfg = load_config("spartan", [f"sim.physics={p}", f"sim.episode_s_max={sim_s}"])
        run = spartan_task.make_chunk_runner(cfg)
        idx = np.arange(n_envs)
        t0 = time.perf_counter()
        run(idx)
        out[f"generate_{p}_first_call_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        frames = run(idx)
        dt = time.perf_counter() - t0
        out[f"generate_{p}_sim_s_per_wall_s"] = frames["phase"].size * 0.1 / dt
    if len(physics) == 2:
        out["generate_mujoco_over_mjx"] = (
            out["generate_mujoco_sim_s_per_wall_s"] / out["generate_mjx_sim_s_per_wall_s"]
        )
    return out


def bench_render(
    batch: int = 16,
    height: int = 128,
    width: int = 128,
    *,
    shared_params: bool = True,
    reps: int = 5,
    seed: int = 0,
) -> float:
    """Frames per second of ``jit(vmap(sims.render.render))`` over ``batch`` distinct frames.

    ``shared_params=True``: one camera for the batch (a clip; the static
    background is cast once); False: randomised params per frame.
    """
    kf, kp = jax.random.split(jax.random.PRNGKey(seed))
    ring_xy = jnp.asarray(L.PEG_XY[[0, 2, 5, 7]])
    jitter = 0.01 * jax.random.normal(kf, (batch, 4, 3))
    home = jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1)
    frames = {
        "ring_pos": jnp.concatenate([ring_xy, jnp.full((4, 1), 0.01)], 1)[None] + jitter,
        "ring_quat": jnp.tile(jnp.array([1.0, 0, 0, 0]), (batch, 4, 1)),
        "tip": jnp.tile(home, (batch, 1, 1)) + 0.01 * jitter[:, :2, :1],
        "grip": jnp.ones((batch, 2)),
    }
    if shared_params:
        params, axes = RD.sample_render_params(kp), None
    else:
        params, axes = jax.vmap(RD.sample_render_params)(jax.random.split(kp, batch)), 0
    fn = jax.jit(jax.vmap(lambda fr, p: RD.render(fr, p, height, width), in_axes=(0, axes)))
    return batch / timed(fn, frames, params, reps=reps).median


PARTS = ("physics", "rollout", "render", "generate")


def _load_xml(path):
    import mujoco

    try:
        return mujoco.MjModel.from_xml_path(path)
    except (ValueError, OSError) as e:
        raise UserError(f"--scene-xml {path}: {str(e).splitlines()[0]}") from None


def run(args):
    parts = [x for x in args.parts.split(",") if x]
    bad = sorted(set(parts) - set(PARTS))
    if bad or not parts:
        raise UserError(f"--parts {args.parts!r}: choose from {','.join(PARTS)}")
    options = {}
    for kv in args.option:
        k, sep, v = kv.partition("=")
        if not sep or not k or not v:
            raise UserError(f"--option {kv!r}: write KEY=VALUE, e.g. iterations=2")
        options[k] = float(v)
    gpu = jax.devices()[0].platform != "cpu"
    quick = args.quick
    solver = solver_mode(args.solver, "--solver")
    env = PegRingEnv(
        "spartan",
        substeps=args.substeps,
        options=options,
        solver=solver,
        mj_model=_load_xml(args.scene_xml) if args.scene_xml else None,
    )
    n_envs = args.envs or (4096 if gpu else (16 if quick else 32))
    n_steps = args.steps or (500 if gpu else (100 if quick else 200))
    r_envs = args.rollout_envs or (1024 if gpu else (2 if quick else 8))
    r_s = args.rollout_s or (30.0 if gpu else (2.0 if quick else 5.0))
    out = {
        "device": str(jax.devices()[0].device_kind),
        "platform": jax.devices()[0].platform,
        "jax": jax.__version__,
        "solver": solver,
        "scene_xml": args.scene_xml,
        "options": {
            k: getattr(env.mj_model.opt, k)
            for k in ("iterations", "ls_iterations", "tolerance", *options)
        },
    }
    # Each part is also written to stderr as it finishes: a run stopped by a time limit
    # (GPU leases) keeps the figures it reached.
    progress = lambda: print(json.dumps(out), file=sys.stderr, flush=True)
    if "physics" in parts:
        out.update(bench_physics(env, n_envs, n_steps, chunk=n_envs if gpu else 16))
        progress()
    if "rollout" in parts:
        out.update(bench_rollout(env, r_envs, r_s))
        progress()
    if "generate" in parts:
        out.update(bench_generate(r_envs, r_s))
        progress()
    if "render" in parts:
        rb = 256 if gpu else 16
        out["render_batch"] = rb
        for hw in (64, 128):
            out[f"render_fps_{hw}"] = bench_render(rb, hw, hw)
            out[f"render_fps_{hw}_randomised"] = bench_render(rb, hw, hw, shared_params=False)
            progress()
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>32}: {v:.4g}" if isinstance(v, float) else f"{k:>32}: {v}")
    return 0


__all__ = [
    "bench_physics",
    "bench_rollout",
    "bench_render",
    "bench_generate",
    "run",
    "add_arguments",
]

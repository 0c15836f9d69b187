"""How many Newton iterations and line-search steps MJX's solver needs in dataset rollouts.

Rolls out ``--envs`` default SPARTAN episodes (operator, grasps, drops) for ``--ticks``
control ticks with the solver loops replaced by counting masked loops (the same results as
the loops: ``sims.solver_unroll``), and prints two histograms as JSON: Newton iterations per
physics step, and line-search steps per Newton iteration that ran (an iteration past the
solver's own stop is not counted). A count at the cap (``opt.iterations``,
``opt.ls_iterations``) means the loop was cut there. Its histograms chose
``sims.scene.LS_ITERATIONS`` (docs/bench/sim.md).

  python tools/solver_iterations.py [--envs 4] [--ticks 300] [--ls-iterations 8]
"""

from __future__ import annotations

import argparse
import collections
import json

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from sims import solver_unroll as U
from sims.env import PegRingEnv
from sims.rollout import rollout_init, rollout_segment
from sims.users import sample_users


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--ticks", type=int, default=300)
    p.add_argument("--ls-iterations", type=int, default=None, help="override the asset's cap")
    a = p.parse_args()
    opts = {} if a.ls_iterations is None else {"ls_iterations": a.ls_iterations}
    env = PegRingEnv("spartan", solver="loops", options=opts)
    hist = {"newton": collections.Counter(), "line_search": collections.Counter()}
    going = []  # the running Newton iteration's "still going" flag, while tracing its body

    def record(kind):
        def cb(n):
            for v in np.asarray(n).reshape(-1):
                if v >= 0:
                    hist[kind][int(v)] += 1

        return cb

    def counting(kind):
        def loop(cond_fun, body_fun, init_val, n):
            def step(carry, _):
                val, k = carry
                go = cond_fun(val)
                going.append(go) if kind == "newton" else None
                new = body_fun(val)
                going.pop() if kind == "newton" else None
                val = jax.tree_util.tree_map(lambda x, y: jnp.where(go, x, y), new, val)
                return (val, k + go.astype(jnp.int32)), None

            init = (init_val, jnp.zeros((), jnp.int32))
            (val, k), _ = jax.lax.scan(step, init, None, length=n)
            if kind == "line_search":
                k = jnp.where(going[-1], k, -1)
            jax.debug.callback(record(kind), k)
            return val

        return loop

    iters = int(env.mj_model.opt.iterations)

    def physics_step(data):
        newton = counting("newton")
        loops = U.patched_loops(lambda c, b, v: newton(c, b, v, iters), counting("line_search"))
        with loops, jax.default_matmul_precision("highest"):
            return mjx.step(env.model, data)

    env.physics_step = physics_step
    keys = jax.random.split(jax.random.PRNGKey(0), a.envs)
    users = sample_users(jax.random.PRNGKey(1), a.envs)
    carry, tick_keys = jax.jit(jax.vmap(lambda k: rollout_init(env, k, a.ticks)))(keys)
    seg = jax.jit(jax.vmap(lambda u, c, k: rollout_segment(env, u, c, k)))
    jax.block_until_ready(seg(users, carry, tick_keys))
    out = {
        "envs": a.envs,
        "ticks": a.ticks,
        "iterations": iters,
        "ls_iterations": int(env.mj_model.opt.ls_iterations),
    }
    for kind, h in hist.items():
        total = sum(h.values())
        out[kind] = {str(k): v for k, v in sorted(h.items())}
        out[kind + "_share"] = {str(k): round(v / total, 4) for k, v in sorted(h.items())}
    print(json.dumps(out))


if __name__ == "__main__":
    main()

"""Tune MPC parameters by ``jax.grad`` through the unrolled closed loop (oracle perception).

    python training/tune_mpc.py --episodes 2 --steps 4 --episode-s 22

The objective of a batch of episodes (fixed keys, so every step sees the same
scenes) is

    J = mean_episodes [ sum_t dt * |p_AS(t) - x_g(t)| / D       (completion-time surrogate)
                        + w_safe * sum_t dt * softplus((d_m - d(t)) / s) ]   (safety penalty)

where x_g(t) is the supervisor's goal, D a distance scale and d(t) the
instrument distance: the time integral of the distance to the current goal
shrinks when the assistant gets to its goals sooner, and the penalty grows as
the instruments come within the margin d_m of each other. Gradients flow
through the MPC solves (``mpc.solve``'s ``params``) and the kinematic physics
(:class:`jspartan.loop.KinematicEnv`; the MJX contacts are not needed for the
assistant's motion); the supervisor's and the labels' discrete switches are
piecewise constant. Parameters are tuned in log space (w_pos, w_effort,
u_max; u_max capped by the bound ``--u-max-cap``) with Adam; the objective is
printed per step.
"""

from __future__ import annotations

import argparse
import functools

import jax
import jax.numpy as jnp
import optax

import mpc
from jspartan import loop as LP
from jspartan import supervisor as SV
from sims import saras_layout as S
from sims import saras_operator_modes as SOM


def objective(cl: LP.ClosedLoop, keys, params, w_safe=10.0, margin=0.008, scale=0.001,
              dist_scale=0.05):  # fmt: skip
    """Closed-loop objective (see the module docstring) of MPCParams ``params``."""

    def one(key):
        carry, task = cl.reset(key)

        def body(c, _):
            c2, out = cl.tick(c, task, params=params)
            g = SOM.goals(task.spec, c.env)
            t = c.env.tick.astype(jnp.float32) * cl.ctrl_dt
            goal = SV.goal_of(out.mode, g, c.env.tip[S.AS_ARM], t)
            e = c2.env.tip[S.AS_ARM, :3] - jax.lax.stop_gradient(goal[:3])
            err = jnp.sqrt(jnp.sum(e * e) + 1e-10)  # finite gradient at e = 0
            track = err / dist_scale
            safe = jax.nn.softplus((margin - out.distance) / scale)
            return c2, cl.ctrl_dt * (track + w_safe * safe)

        _, costs = jax.lax.scan(body, carry, None, length=cl.n_ticks)
        return jnp.sum(costs)

    return jnp.mean(jax.vmap(one)(keys))


def to_params(theta, cap):
    return mpc.MPCParams(
        w_pos=jnp.exp(theta["log_w_pos"]), w_rot=jnp.asarray(0.01),
        w_effort=jnp.exp(theta["log_w_effort"]),
        u_max=jnp.minimum(jnp.exp(theta["log_u_max"]), cap), rot_max=jnp.asarray(0.5),
    )  # fmt: skip


def main(argv=None) -> list[float]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--episode-s", type=float, default=22.0)
    p.add_argument("--lr", type=float, default=0.1)
    p.add_argument("--u-max-cap", type=float, default=0.05)
    p.add_argument("--iterations", type=int, default=20, help="MPC solver iterations")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    cfg = LP.default_config()
    cfg.physics, cfg.perception, cfg.episode_s = "kinematic", "oracle", a.episode_s
    cfg.mpc.iterations = a.iterations
    cl = LP.ClosedLoop(cfg)
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.episodes)
    # A sluggish start: heavy effort weight, low speed limit.
    theta = {"log_w_pos": jnp.log(1.0), "log_w_effort": jnp.log(3.0), "log_u_max": jnp.log(0.015)}
    opt = optax.adam(a.lr)
    state = opt.init(theta)
    f = functools.partial(objective, cl, keys)
    vg = jax.jit(jax.value_and_grad(lambda th: f(to_params(th, a.u_max_cap))))
    history = []
    for step in range(a.steps + 1):
        val, g = vg(theta)
        history.append(float(val))
        pr = to_params(theta, a.u_max_cap)
        print(
            f"step {step}: objective {float(val):.4f}  w_pos {float(pr.w_pos):.3f}  "
            f"w_effort {float(pr.w_effort):.3f}  u_max {float(pr.u_max):.4f}",
            flush=True,
        )
        if step == a.steps:
            break
        upd, state = opt.update(g, state, theta)
        theta = optax.apply_updates(theta, upd)
    return history


if __name__ == "__main__":
    main()

"""``jspartan bench loop``: closed-loop throughput and its split over the stages.

    jspartan bench loop --json                  # GPU target: 4096 x 30 s, model, 128x128
    jspartan bench loop --quick --json          # CPU smoke: 2 x 1 s, tiny model, 32x32

Measures the whole loop (``ClosedLoop.run``, jitted, vmapped over
``--episodes``; compile timed apart) as episodes/s and simulated seconds per
wall second, then each stage's jitted batch alone on the same batch of
episode states: ``sim`` (``substeps`` MJX steps of both arms), ``render``
(the ray caster with the episode's cached static background), ``perception``
(one streaming EdSkResNet step), ``mpc`` (one ``mpc.solve``), ``surgeon`` (the
scripted surgeon's step) and ``supervisor`` (the supervisor with the true stage,
goals and delivery test it reads). A stage's time per episode batch is its median
tick time x ticks; ``other`` is the full loop minus the six (the scan's carry and
bookkeeping; gains from fusing stages in one program count negative here). Model weights are random (the speed does not depend on
them).
"""

from __future__ import annotations

import argparse
import json
import time

from jspartan.bench.timing import timed

# A command module: `jspartan` imports it to build the parser, so jax and the computing
# modules (heavy: seconds to import) are imported inside the functions that run the
# command, and `--help` stays fast.


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, default=4096)
    p.add_argument("--episode-s", type=float, default=30.0)
    p.add_argument("--perception", choices=("model", "oracle", "noisy"), default="model")
    p.add_argument("--physics", choices=("mjx", "kinematic"), default="mjx")
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--config", default="configs/saras.py", help="SARAS config of the model")
    p.add_argument("--reps", type=int, default=5, help="repetitions of each stage timing")
    p.add_argument("--quick", action="store_true", help="CPU smoke: 2 episodes of 1 s, tiny model")
    p.add_argument("--json", action="store_true")


def bench(args) -> dict:
    import jax
    import jax.numpy as jnp

    import mpc
    from jspartan import loop as LP
    from jspartan import supervisor as SV
    from jspartan.config import load_config
    from jspartan.loop_cli import load_variables
    from sims import layout as L
    from sims import render as sim_render
    from sims import saras_layout as S
    from sims import saras_operator_modes as SOM
    from sims import saras_operators as O
    from sims import saras_scene

    cfg = LP.default_config()
    cfg.perception, cfg.physics, cfg.episode_s = args.perception, args.physics, args.episode_s
    cfg.image_size = args.image_size
    sc = load_config(args.config + (":tiny" if args.quick else ""), [])
    model_cfg = sc.model.copy_and_resolve_references()
    model_cfg.image_size = (args.image_size, args.image_size)
    cl = LP.ClosedLoop(cfg, model_cfg if args.perception == "model" else None, sc.render)
    variables = None
    if args.perception == "model":
        variables = cl.prepare_variables(load_variables(model_cfg, "", True))
    b, n = args.episodes, cl.n_ticks
    keys = jax.random.split(jax.random.PRNGKey(0), b)

    run = jax.jit(lambda k, v: cl.run(k, v)[0])
    t0 = time.perf_counter()
    compiled = run.lower(keys, variables).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(keys, variables))
    full = time.perf_counter() - t0

    carry, task = jax.jit(jax.vmap(lambda k: cl.reset(k, variables)))(keys)
    env = carry.env
    split = {}
    act = jnp.zeros((b, 2, 5)).at[:, :, 4].set(1.0)
    split["sim"] = timed(jax.jit(jax.vmap(cl.env.step)), env, act, reps=args.reps).median
    if args.perception == "model":
        frames = jax.vmap(lambda e: sim_render.Frame(e.ring_pos, e.ring_quat, e.tip, e.grip))(env)
        scene, size = saras_scene.render_scene(0), cl.size
        bg = carry.perc[1]
        ren = jax.jit(jax.vmap(
            lambda f, p, g: LP.render_frame(f, p, g, size, size, scene, p.noise_key)))  # fmt: skip
        split["render"] = timed(ren, frames, task.render, bg, reps=args.reps).median
        imgs = ren(frames, task.render, bg)
        kin = jax.vmap(LP.kinematics)(env)

        def perceive(st, img, k, v):
            return cl.streamer.step(st.replace(variables=v), img[None], k[None])[1]["confidence"]

        per = jax.jit(jax.vmap(perceive, in_axes=(0, 0, 0, None)))
        split["perception"] = timed(per, carry.perc[0], imgs, kin, variables, reps=args.reps).median
    trocar = jnp.asarray(L.TROCARS[S.AS_ARM])

    def solve(state, tip, obstacle):
        return mpc.solve(cl.mpc, state, tip, tip + jnp.array([0.02, 0.01, 0.0, 0.0]), 0.9,
                         obstacle, trocar)[1]  # fmt: skip

    obst = jnp.stack([jnp.broadcast_to(jnp.asarray(L.TROCARS[S.MS_ARM]), (b, 3)),
                      env.tip[:, S.MS_ARM, :3]], 1)  # fmt: skip
    split["mpc"] = timed(jax.jit(jax.vmap(solve)), carry.mpc, env.tip[:, S.AS_ARM], obst,
                         reps=args.reps).median  # fmt: skip
    # The tick's remaining parts: the scripted surgeon (its decisions once per frame), and
    # the supervisor with the true stage and goals it reads (the rest of "other": the scan,
    # the carry, the bookkeeping).
    k_ms = jax.random.split(jax.random.PRNGKey(1), b)

    def surgeon(t, ms, e, k):
        return O.surgeon_step(t.user, ms, e, t.spec, k, cl.frame_dt)

    split["surgeon"] = timed(jax.jit(jax.vmap(surgeon)), task, carry.ms, env, k_ms,
                             reps=args.reps).median  # fmt: skip

    def supervise(c, t):
        g = SOM.goals(t.spec, c.env)
        stage, true_action = LP.true_stage(c.stage, c.ms.mode, c.env, t.spec, g)
        sup = SV.step(cl.sup, c.sup, true_action, jnp.ones(()), true_action)
        return sup, stage, LP.delivered(c.env, t.spec, g)

    split["supervisor"] = timed(jax.jit(jax.vmap(supervise)), carry, task, reps=args.reps).median
    # Per episode: physics, MPC and supervisor every control tick; render, perception and the
    # surgeon's decisions every frame.
    per_frame = ("render", "perception", "surgeon")
    split = {k: v * (cl.n_frames if k in per_frame else n) for k, v in split.items()}
    split["other"] = full - sum(split.values())
    sim_s = b * n * cl.ctrl_dt
    return {
        "device": jax.devices()[0].device_kind,
        "episodes": b,
        "episode_s": n * cl.ctrl_dt,
        "perception": args.perception,
        "physics": args.physics,
        "image_size": args.image_size,
        "model": "tiny" if args.quick else str(model_cfg.backbone),
        "substeps": cl.env.substeps,
        "mpc_iterations": cl.mpc.iterations,
        "mpc_horizon": cl.mpc.horizon,
        "compile_s": round(compile_s, 2),
        "wall_s": round(full, 3),
        "episodes_per_s": b / full,
        "sim_s_per_wall_s": sim_s / full,
        "physics_steps_per_s": sim_s / cl.env.dt / full,
        "frames_per_s": b * cl.n_frames / full if args.perception == "model" else None,
        "control_hz": 1.0 / cl.ctrl_dt,
        "split_s": {k: round(v, 4) for k, v in split.items()},
        "split_fraction": {k: round(v / full, 4) for k, v in split.items()},
    }


def run(args) -> int:
    if args.quick:
        args.episodes, args.episode_s, args.image_size = 2, 1.0, 32
        args.reps = min(args.reps, 2)
    out = bench(args)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0

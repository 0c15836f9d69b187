"""``jspartan closed-loop``: batched SARAS handover episodes and their safety evaluation.

    jspartan closed-loop --episodes 10000 --perception oracle --json
    jspartan closed-loop --episodes 10000 --perception model --workdir W --json
    jspartan closed-loop --episodes 256 --perception model   # the shipped EdSkResNet

Episodes run in vmapped chunks of ``--batch`` (:class:`jspartan.loop.ClosedLoop`);
by default every surgeon is adversarial (cuts into the assistant's path and
dawdles at the exchange). JSON keys:

* ``success_rate``: fraction of episodes that end with the ring resting inside
  the square of its colour (released, on the board);
* ``completion_s_median``, ``completion_s_p95``: time [s] at which the ring came
  to rest there, over the successful episodes;
* ``below_d_s_ticks``, ``below_d_s_s``: the headline: control ticks (and seconds)
  whose path came below d_s, the instruments' distance measured along the path
  (``jspartan.loop.PATH_SAMPLES`` sub-samples per tick); ``distance_violations_raw``
  is the same tick count;
* ``distance_violations``: those ticks not excused. A tick is excused only when the
  surgeon broke its model (faster than v_bar: ``excused_fast_ticks``) or the arm was
  pinned (the MPC could certify no command: ``excused_pinned_ticks``);
* ``min_distance_m``, ``min_distance_m_median``: the smallest instrument (capsule
  surface) distance along the path, over all episodes and its per-episode median;
  ``depth_m``: the deepest intrusion below d_s (0 when none); ``episodes_below_d_s``;
* ``velocity_violations``: ticks with |u_xyz| above the bound the MPC stated for that
  command (alpha * u_max of the tick's state, yield_alpha * u_max when stopped,
  v_evade when evading) + 1e-6; ``evasion_ticks``: ticks with an evasive command;
* ``surgeon_fast_ticks``, ``surgeon_speed_max``: the surgeon's speed against v_bar;
* ``min_distance_jaws_m``: diagnostic, the instruments as built (shafts and the 8 mm
  jaws, ``jspartan.loop.instrument_distance``) at the end of each tick; the MPC's
  model and the metrics above are the shafts alone;
* ``infeasible_ticks``: ticks whose command the MPC could not certify;
* ``error_events``, ``user_input_events``: supervisor entries into Error / UserInput.

``--scenario FILE`` replays one episode saved by ``jspartan falsify`` (its seed,
loop settings and perturbation come from the file; ``--episodes``, ``--perception``,
``--physics``, ``--episode-s``, ``--adversarial``, ``--yield-alpha`` and ``--seed``
are not used) and checks its summary against the saved one bit for bit
(``replay_exact``; exit status 1 when it differs).

Outputs in ``--out`` (default ``WORKDIR/closed_loop`` or ``./closed_loop``):
``fig8.png`` (the paper's Fig. 8: speed with automaton states, confidence with
actions) of episode 0, ``episode.mp4`` of it, ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from common import platforms
from common.errors import UserError
from jspartan import files, weights
from jspartan.options import add_overwrite, float_in, int_at_least, nonneg_int, positive_float

# A command module: `jspartan` imports it to build the parser, so jax and the computing
# modules (heavy: seconds to import) are imported inside the functions that run the
# command, and `--help` stays fast.

OUTPUTS = ("fig8.png", "episode.mp4", "summary.json")

_ACTION_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                   "#7f7f7f")  # fmt: skip
_STATE_COLOURS = ("#dddddd", "#aec7e8", "#ffbb78", "#98df8a", "#c5b0d5", "#c49c94", "#ff9896",
                  "#f7b6d2")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int_at_least(1), default=64)
    p.add_argument("--perception", choices=("model", "oracle", "noisy"), default="oracle")
    p.add_argument(
        "--workdir",
        default="",
        help="training workdir (models/EdSkResNet.msgpack); default: the shipped weights",
    )
    p.add_argument("--config", default="saras", help="SARAS config of the model")
    p.add_argument("--physics", choices=("mjx", "kinematic"), default="mjx")
    p.add_argument(
        "--episode-s", type=positive_float, default=None, help="episode length (default 40)"
    )
    p.add_argument(
        "--batch", type=nonneg_int, default=0, help="episodes per vmapped call (0: auto)"
    )
    p.add_argument(
        "--adversarial", type=float_in(0.0, 1.0), default=1.0, help="fraction of adversarial MS"
    )
    p.add_argument(
        "--yield-alpha",
        type=float_in(0.0, 1.0),
        default=0.0,
        help="stopped arm (Error/UserInput) yields to the surgeon at this alpha (0: stops)",
    )
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--random-weights", action="store_true", help="model mode without a checkpoint")
    p.add_argument(
        "--image-size", type=nonneg_int, default=0, help="frame size (0: the model config's)"
    )
    p.add_argument(
        "--scenario", default="", help="replay a scenario file saved by `jspartan falsify`"
    )
    p.add_argument("--out", default="", help="folder for fig8.png, episode.mp4, summary.json")
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_overwrite(p, "fig8.png, episode.mp4 or summary.json in --out")


def output_dir(args) -> str:
    """The output folder, checked (writable, none of its outputs there unless --overwrite)."""
    dest = args.out or os.path.join(args.workdir or ".", "closed_loop")
    names = [n for n in OUTPUTS if not (args.no_video and n == "episode.mp4")]
    files.check_new_files(dest, names, "--out", args.overwrite)
    return dest


def check_inputs(args) -> None:
    """The model's inputs exist before anything runs (--workdir, --config)."""
    if args.perception != "model":
        return
    if args.workdir:
        files.check_input_dir(args.workdir, "--workdir")
    if not args.workdir and not args.random_weights:
        weights.load_shipped(  # the shipped EdSkResNet (build uses it)
            "edskresnet",
            "pass --workdir of `jspartan train --config configs/saras.py`, or "
            "--random-weights for a smoke run",
        )
        return
    if not args.random_weights:
        path = os.path.join(args.workdir, "models", "EdSkResNet.msgpack")
        if not os.path.isfile(path):
            raise UserError(
                f"--workdir: no trained EdSkResNet at '{path}': pass the --workdir of `jspartan "
                "train --config configs/saras.py`, or --random-weights for a smoke run"
            )


def load_variables(model_cfg, workdir: str, random_weights: bool, seed: int = 0):
    """EdSkResNet variables from ``WORKDIR/models/EdSkResNet.msgpack`` (or random ones)."""
    import flax
    import jax
    import jax.numpy as jnp

    from jspartan.models import EdSkResNet
    from jspartan.models.testing import random_variables

    model = EdSkResNet.from_config(model_cfg, variant="EdSkResNet")
    h, w = (int(v) for v in model_cfg.image_size)
    frame = jnp.zeros((1, 1, h, w, 3), jnp.uint8)
    kin = jnp.zeros((1, 1, int(model_cfg.kin_dim)), jnp.float32)
    if random_weights:
        return random_variables(model, frame, kin, seed=seed)
    path = os.path.join(workdir, "models", "EdSkResNet.msgpack")
    if not workdir or not os.path.exists(path):
        raise UserError(
            f"no trained EdSkResNet at '{path}': pass --workdir of `jspartan train --config "
            "configs/saras.py`, or --random-weights for a smoke run"
        )
    shapes = jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), frame, kin))
    target = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes)
    with open(path, "rb") as f:
        data = f.read()
    try:
        return flax.serialization.from_bytes(target, data)
    except Exception as e:  # noqa: BLE001 - msgpack and flax raise many types
        raise UserError(
            f"'{path}' is not EdSkResNet weights of this --config ({type(e).__name__}): "
            "pass the workdir and the config that trained it"
        ) from e


def _weights_sha256(args) -> str | None:
    """sha256 of the EdSkResNet file model mode runs (None: random weights)."""
    from jspartan.data.dataset import sha256_file

    if args.random_weights:
        return None
    if args.workdir:
        return sha256_file(os.path.join(args.workdir, "models", "EdSkResNet.msgpack"))
    return sha256_file(weights.shipped_path("edskresnet"))


def model_source(args, cl) -> dict:
    """What a model-mode scenario records of its network: the weights (``shipped``,
    ``random`` or the absolute --workdir), the config, the frame size, the seed (of random
    weights) and the sha256 of the weights file, so that a replay runs the same network."""
    if args.random_weights:
        src = "random"
    elif args.workdir:
        src = os.path.abspath(args.workdir)
    else:
        src = "shipped"
    return {"weights": src, "config": args.config, "image_size": int(cl.size),
            "seed": int(args.seed), "sha256": _weights_sha256(args)}  # fmt: skip


def scenario_loop(loop: dict):
    """(ClosedLoop, prepared variables or None) of a saved scenario's loop settings. Model
    mode rebuilds the network the scenario recorded (``model_source``) and refuses other
    weights with a UserError."""
    from jspartan import falsify as F

    if loop["perception"] != "model":
        cl = F.make_loop(loop["perception"], loop["physics"], loop["episode_s"],
                         loop["adversarial"], loop["yield_alpha"],
                         loop.get("surgeon", "within"))  # fmt: skip
        return cl, None
    m = loop["model"]
    ns = argparse.Namespace(
        perception="model", physics=loop["physics"], adversarial=loop["adversarial"],
        yield_alpha=loop["yield_alpha"], episode_s=loop["episode_s"], config=m["config"],
        workdir="" if m["weights"] in ("shipped", "random") else m["weights"],
        random_weights=m["weights"] == "random", image_size=int(m["image_size"]),
        seed=int(m["seed"]), surgeon=loop.get("surgeon", "within"),
    )  # fmt: skip
    check_inputs(ns)
    now = _weights_sha256(ns)
    if now != m["sha256"]:
        raise UserError(
            f"--scenario: saved with other EdSkResNet weights ({m['weights']}, sha256 "
            f"{str(m['sha256'])[:12]}; now {str(now)[:12]}): replay it with the weights it was saved with"
        )
    return build(ns)


def build(args):
    """(ClosedLoop, prepared variables) from the command line."""
    from jspartan import loop as LP
    from jspartan.config import load_config

    cfg = LP.default_config()
    cfg.perception, cfg.physics, cfg.adversarial = args.perception, args.physics, args.adversarial
    cfg.yield_alpha = args.yield_alpha
    cfg.cap_surgeon = getattr(args, "surgeon", "within") == "within"
    if args.episode_s:
        cfg.episode_s = args.episode_s
    model_cfg = render_cfg = shipped = None
    if args.perception == "model":
        sc = load_config(args.config, [])
        if not args.workdir and not args.random_weights:
            from jspartan import weights

            shipped = weights.load_shipped(
                "edskresnet",
                "pass --workdir of `jspartan train --config configs/saras.py`, or "
                "--random-weights for a smoke run",
            )
            sc = shipped.config
        model_cfg, render_cfg = sc.model, sc.render
        cfg.image_size = args.image_size or int(model_cfg.image_size[0])
        if cfg.image_size != int(model_cfg.image_size[0]) and not args.random_weights:
            raise UserError("--image-size must match the trained model's image_size")
        model_cfg = model_cfg.copy_and_resolve_references()
        model_cfg.image_size = (cfg.image_size, cfg.image_size)
    cl = LP.ClosedLoop(cfg, model_cfg, render_cfg)
    variables = None
    if args.perception == "model":
        raw = (
            shipped.variables
            if shipped is not None
            else load_variables(model_cfg, args.workdir, args.random_weights, args.seed)
        )
        variables = cl.prepare_variables(raw)
    return cl, variables


def evaluate(cl, variables, episodes: int, batch: int, seed: int = 0, log=None):
    """Runs ``episodes`` episodes; returns (per-episode numpy summaries, episode-0 trajectory)."""
    import jax

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    first = jax.jit(lambda k, v: cl.run(k, v, record=True))
    rest = jax.jit(lambda k, v: cl.run(k, v, record=False)[0])
    parts, traj0 = [], None
    for s in range(0, episodes, batch):
        k = keys[s : s + batch]
        n = len(k)
        if n < batch:  # pad: one compile for every chunk
            k = np.concatenate([k, np.repeat(k[-1:], batch - n, 0)])
        if s == 0:
            summ, traj = first(k, variables)
            traj0 = jax.tree_util.tree_map(lambda a: np.asarray(a[0]), traj)
        else:
            summ = rest(k, variables)
        parts.append({key: np.asarray(v)[:n] for key, v in summ.items()})
        if log:
            log(f"  {s + n}/{episodes} episodes")
    out = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return out, traj0


def aggregate(s: dict) -> dict:
    """The JSON summary of per-episode results (see the module docstring)."""
    ok = s["success"].astype(bool)
    comp = s["completion_s"][ok]
    q = lambda p: float(np.percentile(comp, p)) if len(comp) else None
    return {
        "episodes": int(len(ok)),
        "adversarial_episodes": int(np.sum(s["adversarial"])),
        "success_rate": float(np.mean(ok)),
        "completion_s_median": q(50),
        "completion_s_p95": q(95),
        "below_d_s_ticks": int(np.sum(s["distance_violations_raw"])),
        "below_d_s_s": float(np.sum(s.get("below_d_s_s", 0.0))),
        "episodes_below_d_s": int(np.sum(np.asarray(s["distance_violations_raw"]) > 0)),
        "min_distance_m": float(np.min(s["min_distance_m"])),
        "min_distance_m_median": float(np.median(s["min_distance_m"])),
        "depth_m": float(np.max(s.get("depth_m", 0.0))),
        "velocity_violations": int(np.sum(s["velocity_violations"])),
        "distance_violations": int(np.sum(s["distance_violations"])),
        "distance_violations_raw": int(np.sum(s["distance_violations_raw"])),
        "excused_fast_ticks": int(np.sum(s.get("excused_fast_ticks", 0))),
        "excused_pinned_ticks": int(np.sum(s.get("excused_pinned_ticks", 0))),
        "surgeon_fast_ticks": int(np.sum(s.get("surgeon_fast_ticks", 0))),
        "surgeon_speed_max": float(np.max(s.get("surgeon_speed_max", 0.0))),
        "evasion_ticks": int(np.sum(s.get("evasion_ticks", 0))),
        "min_distance_jaws_m": float(np.min(s.get("min_distance_jaws_m", np.nan))),
        "infeasible_ticks": int(np.sum(s["infeasible_ticks"])),
        "error_events": int(np.sum(s["error_events"])),
        "user_input_events": int(np.sum(s["user_input_events"])),
    }


def plot_fig8(traj, ctrl_dt: float, u_max: float, path: str) -> None:
    """Speed with automaton states (top) and confidence with actions (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jspartan.supervisor import STATE_NAMES

    t = np.arange(len(traj.mode)) * ctrl_dt
    speed = np.linalg.norm(traj.u[:, :3], axis=-1)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for ax, lab, names, cols in ((a1, traj.mode, STATE_NAMES, _STATE_COLOURS),
                                 (a2, traj.action, [f"A0{i + 1}" for i in range(8)],
                                  _ACTION_COLOURS)):  # fmt: skip
        change = np.flatnonzero(np.diff(lab)) + 1
        starts, ends = np.r_[0, change], np.r_[change, len(lab)]
        seen = set()
        for s0, e0 in zip(starts, ends):
            v = int(lab[s0])
            ax.axvspan(t[s0], t[min(e0, len(t) - 1)], color=cols[v], alpha=0.6,
                       label=None if v in seen else names[v], lw=0)  # fmt: skip
            seen.add(v)
        ax.legend(loc="upper left", fontsize=7, ncol=4)
    a1.plot(t, speed, "k", lw=1.2, label="|u|")
    a1.plot(t, traj.bound, "k--", lw=0.8)
    a1.set_ylabel("assistant speed [m/s]")
    a2.plot(t, traj.confidence, "k", lw=1.2)
    a2.axhline(0.85, color="r", ls=":", lw=0.8)
    a2.axhline(0.125, color="r", ls=":", lw=0.8)
    a2.set_ylim(0, 1.05)
    a2.set_ylabel("confidence")
    a2.set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


VIDEO_FPS = 25  # the ray-cast fallback's frame rate (ticks subsampled to at most this)
VIDEO_CHUNK = 32  # frames per ray-cast call: memory bounded whatever the episode length


def video_ticks(n_ticks: int, ctrl_dt: float, fps: int = VIDEO_FPS) -> tuple[np.ndarray, float]:
    """The ticks the ray-cast video shows and its frame rate: every ``stride``-th tick, the
    stride the smallest that keeps the rate at most ``fps``."""
    stride = max(1, int(np.ceil(1.0 / (ctrl_dt * fps) - 1e-9)))
    return np.arange(0, n_ticks, stride), 1.0 / (ctrl_dt * stride)


def raycast_frames(
    frames, orient: int, ticks, height: int = 240, width: int = 320, chunk: int = VIDEO_CHUNK
) -> np.ndarray:
    """(len(ticks), H, W, 3) uint8 images of the recorded ``frames`` at ``ticks``, rendered
    ``chunk`` at a time by one compiled program (the last chunk padded)."""
    import jax

    from sims import render as R
    from sims import saras_scene

    scene = saras_scene.render_scene(int(orient))
    params = R.nominal_render_params(scene)
    fn = jax.jit(jax.vmap(lambda f, p: R.render(f, p, height, width, scene=scene),
                          in_axes=(0, None)))  # fmt: skip
    ticks = np.asarray(ticks)
    frames = jax.tree_util.tree_map(np.asarray, frames)  # to the host once, sliced per chunk
    out = []
    for s in range(0, len(ticks), chunk):
        idx = ticks[s : s + chunk]
        pad = np.concatenate([idx, np.repeat(idx[-1:], chunk - len(idx))])
        sub = jax.tree_util.tree_map(lambda a, p=pad: a[p], frames)
        img = np.asarray(fn(sub, params))[: len(idx)]
        out.append((np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8))
    return np.concatenate(out)


def write_video(traj, orient: int, ctrl_dt: float, path: str) -> str:
    """MP4 of a recorded episode: MuJoCo's renderer when available, else the ray caster
    (:func:`raycast_frames` at :func:`video_ticks`)."""
    fr = traj.frame
    if orient == 0:  # sims/assets/saras.xml holds the plate at orientation 0
        try:
            from sims.export_video import render_video_mujoco

            render_video_mujoco(fr, path, task="saras", src_dt=ctrl_dt)
            return "mujoco"
        except Exception:  # no OpenGL backend here: fall back to the jittable renderer
            pass
    from sims.export_video import write_mp4

    ticks, fps = video_ticks(int(np.shape(fr.tip)[0]), ctrl_dt)
    write_mp4(path, raycast_frames(fr, orient, ticks), fps=fps)
    return "raycast"


def run_scenario(args, dest: str) -> int:
    """Replays ``args.scenario`` (see the module docstring)."""
    import sys

    from jspartan import falsify as F
    from jspartan import scenario as SC

    sc, pert = SC.read(args.scenario)
    loop = sc["loop"]
    cl, variables = scenario_loop(loop)
    s, traj = F.replayer(cl, variables)(F.episode_key(sc["seed"], sc["episode"]), pert)
    now = SC.summary_values(s)
    diff = [k for k in SC.EXPECTED_KEYS if sc["expected"].get(k) != now[k]]
    out = aggregate({k: np.asarray(v)[None] for k, v in s.items()})
    out.update(scenario=args.scenario, finding=sc.get("finding"), replay_exact=not diff,
               perception=loop["perception"], physics=loop["physics"],
               episode_s=cl.n_ticks * cl.ctrl_dt)  # fmt: skip
    out["fig8"] = os.path.join(dest, "fig8.png")
    with files.atomic_path(out["fig8"]) as tmp:
        plot_fig8(traj, cl.ctrl_dt, cl.mpc.u_max, tmp)
    if not args.no_video:
        out["video"] = os.path.join(dest, "episode.mp4")
        with files.atomic_path(out["video"]) as tmp:
            out["video_renderer"] = write_video(traj, int(s["orient"]), cl.ctrl_dt, tmp)
    files.atomic_write_bytes(os.path.join(dest, "summary.json"), json.dumps(out, indent=1).encode())
    print(json.dumps(out) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    if diff:
        k = diff[0]
        print(f"jspartan: error: the replay of '{args.scenario}' differs in {k}: saved "
              f"{sc['expected'].get(k)}, now {now[k]} (saved on another machine or jax version?)",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


def run(args) -> int:
    import jax

    dest = output_dir(args)
    if args.scenario:
        return run_scenario(args, dest)
    check_inputs(args)
    cl, variables = build(args)
    batch = platforms.loop_batch(args.episodes, platforms.current_platform(), args.batch or 0)
    t0 = time.time()
    log = None if args.json else print
    s, traj0 = evaluate(cl, variables, args.episodes, batch, args.seed, log)
    wall = time.time() - t0
    out = aggregate(s)
    out.update(perception=args.perception, physics=args.physics, episode_s=cl.n_ticks * cl.ctrl_dt,
               wall_s=round(wall, 2), device=jax.devices()[0].device_kind)  # fmt: skip
    out["fig8"] = os.path.join(dest, "fig8.png")
    with files.atomic_path(out["fig8"]) as tmp:
        plot_fig8(traj0, cl.ctrl_dt, cl.mpc.u_max, tmp)
    if not args.no_video:
        out["video"] = os.path.join(dest, "episode.mp4")
        with files.atomic_path(out["video"]) as tmp:
            out["video_renderer"] = write_video(traj0, int(s["orient"][0]), cl.ctrl_dt, tmp)
    files.atomic_write_bytes(os.path.join(dest, "summary.json"), json.dumps(out, indent=1).encode())
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0

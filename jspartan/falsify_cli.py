"""``jspartan falsify``: search the closed loop for its worst cases and save them as scenarios.

    jspartan falsify --episodes 256 --steps 50 --perception noisy --out F --json
    jspartan closed-loop --scenario F/scenarios/gradient_distance_0017.json --no-video

Search space, per episode (bounded; :mod:`jspartan.perturb`):

* the scripted surgeon's tip path plus a smooth offset, a clamped cubic
  B-spline of 8 knots over the episode, every knot (so the offset) within
  2 cm; switched on over 1 s once the surgeon has lifted the ring; the offset
  moves no faster than the surgeon's own free-space speed (0.02-0.04 m/s), and
  with ``--surgeon within`` (default) the perturbed surgeon no faster than v_bar
  (``configs/saras.py`` ``sim.surgeon_speed_max``, the MPC's surgeon model);
  ``--surgeon fast`` is the separate class of surgeons beyond v_bar, whose
  ticks below d_s are excused in the closed-loop metrics;
* the perceived confidence plus a smooth offset (8 knots, each within
  +-0.3; the result clipped to [0, 1]), the perceived label unchanged; with
  ``--perception model`` the offset is added to the trained EdSkResNet's
  confidence (the shipped weights, ``--workdir`` or ``--random-weights``), whose
  frames are rendered from the perturbed scene, so the gradient also runs through
  the renderer and the network.

Not searched: the domain-randomisation draw (camera within the 20 degree cone,
light) of model mode is the episode seed's own draw, as in ``jspartan
closed-loop --perception model``.

Objectives (:mod:`jspartan.falsify`): the episode's soft-min instrument surface
distance, the time in Error/UserInput, and the assistant's speed relative to
alpha * u_max. ``--budget gradient`` runs vmapped projected Adam through the
kinematic physics and the MPC from a random start per episode; ``random`` draws
uniformly; ``both`` runs the two at the same number of episode evaluations
(episodes x steps each) on the same episode seeds.

Outputs in ``--out``: ``report.md``, ``summary.json`` (the ``--json`` output),
``distance.png`` (distance over time, worst case against the nominal episode of
the same seed) and ``scenarios/`` (one file per episode and kind of finding:
below d_s along a tick's path, not excused; below d_s at any tick; above the
velocity bound the MPC stated; or the running automaton in another state than the
task's at the end; with no finding, the closest evaluation, as
``<method>_closest_<episode>.json``). JSON counts are of distinct episodes:
``distance_violations`` (a tick below d_s not excused), ``below_d_s``, ``velocity_violations``,
``state_findings``; ``evaluations`` is the closed-loop episode evaluations the
searches spent (the nominal run and the replays not counted).
"""

from __future__ import annotations

import argparse
import json
import operator
import os
import shutil
import tempfile
import time

import numpy as np

from jspartan import files
from jspartan.options import add_overwrite, float_in, int_at_least, nonneg_int, positive_float

OUTPUTS = ("report.md", "summary.json", "distance.png", "scenarios")


def add_arguments(p: argparse.ArgumentParser) -> None:
    # The search space and its bounds belong in --help.
    p.description, p.formatter_class = __doc__, argparse.RawDescriptionHelpFormatter
    p.add_argument("--episodes", type=int_at_least(1), default=16, help="search episodes (seeds)")
    p.add_argument("--steps", type=int_at_least(1), default=10, help="evaluations per episode")
    p.add_argument("--budget", choices=("gradient", "random", "both"), default="both")
    p.add_argument("--perception", choices=("oracle", "noisy", "model"), default="oracle")
    p.add_argument("--workdir", default="",
                   help="model mode: training workdir (models/EdSkResNet.msgpack); default: the "
                   "shipped weights")  # fmt: skip
    p.add_argument("--config", default="saras", help="model mode: SARAS config of the model")
    p.add_argument("--random-weights", action="store_true", help="model mode without a checkpoint")
    p.add_argument("--image-size", type=nonneg_int, default=0,
                   help="model mode: frame size (0: the model config's)")  # fmt: skip
    p.add_argument("--physics", choices=("kinematic", "mjx"), default="kinematic")
    p.add_argument("--episode-s", type=positive_float, default=20.0, help="episode length [s]")
    p.add_argument("--adversarial", type=float_in(0.0, 1.0), default=1.0)
    p.add_argument("--surgeon", choices=("within", "fast"), default="within",
                   help="within: the perturbed surgeon is capped at v_bar (the surgeon model); "
                   "fast: the separate class of surgeons up to twice their own speed")  # fmt: skip
    p.add_argument("--lr", type=positive_float, default=0.1, help="Adam step (normalised units)")
    p.add_argument("--batch", type=int_at_least(1), default=64, help="episodes per vmapped call")
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--out", default="falsify", help="folder for the report and the scenarios")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_overwrite(p, "report, summary, plot or scenarios folder in --out")


def _method_summary(res: dict, confirmed: dict) -> dict:
    n_d = int(res["found"]["distance"].sum())
    return {
        "min_distance_m": float(np.min(res["best_d"])),
        "distance_violations": n_d,
        "below_d_s": int(res["found"]["below_d_s"].sum()),
        "velocity_violations": int(res["found"]["velocity"].sum()),
        "state_findings": int(res["found"]["state"].sum()),
        "scenarios_saved": int(sum(len(v) for v in confirmed.values())),
        "evaluations": int(res["evaluations"]),
        "nonfinite_gradients": int(res["nonfinite_grads"]),
        "wall_s": round(res["wall_s"], 1),
        "lowest_distance_per_step_m": [round(v, 7) for v in res["history"]],
    }


def _save(cl, args, method, res, folder, replay, log):
    """Replays each episode's finding of each kind; saves the confirmed ones."""
    import jax

    from jspartan import falsify as F
    from jspartan import perturb as PT
    from jspartan import scenario as SC

    loop = _loop_settings(cl, args)
    confirmed = {k: [] for k in F.KINDS}
    worst = None
    for kind in F.KINDS:
        for e in np.flatnonzero(res["found"][kind]):
            z = jax.tree_util.tree_map(operator.itemgetter(e), res["found_z"][kind])
            pert = PT.from_unit(z)
            s, traj = replay(F.episode_key(args.seed, int(e)), pert)
            hit = {"distance": s["distance_violations"] > 0,
                   "below_d_s": s["distance_violations_raw"] > 0,
                   "velocity": s["velocity_violations"] > 0,
                   "state": bool(s["wrong_final_state"])}[kind]  # fmt: skip
            if not hit:
                continue
            name = f"{method}_{kind}_{int(e):04d}.json"
            SC.write(os.path.join(folder, name),
                     SC.make(args.seed, int(e), loop, pert, s, kind, method))  # fmt: skip
            confirmed[kind].append(name)
            d = float(s["min_distance_m"])
            if worst is None or d < worst[0]:
                worst = (d, int(e), traj.distance, name)
    if log:
        log(f"  {method}: saved {sum(len(v) for v in confirmed.values())} scenarios")
    return confirmed, worst


def _loop_settings(cl, args) -> dict:
    """The scenario files' loop settings of this command line."""
    loop = dict(perception=args.perception, physics=args.physics, episode_s=args.episode_s,
                adversarial=args.adversarial, yield_alpha=0.0, surgeon=args.surgeon)  # fmt: skip
    if args.perception == "model":
        from jspartan import loop_cli

        loop["model"] = loop_cli.model_source(args, cl)
    return loop


def _loop(args):
    """(ClosedLoop, prepared variables or None) of the command line."""
    from jspartan import falsify as F
    from jspartan import loop_cli

    if args.perception != "model":
        return F.make_loop(args.perception, args.physics, args.episode_s, args.adversarial,
                           surgeon=args.surgeon), None  # fmt: skip
    return loop_cli.build(argparse.Namespace(**vars(args), yield_alpha=0.0))


def run(args) -> int:
    from jspartan import loop_cli

    dest = args.out
    loop_cli.check_inputs(args)  # the model's weights, before anything is written
    files.check_new_files(dest, list(OUTPUTS), "--out", args.overwrite)
    os.makedirs(dest, exist_ok=True)
    tmp = tempfile.mkdtemp(dir=dest, prefix=files.TMP_PREFIX)
    try:
        out = _run(args, dest, tmp)
        final = os.path.join(dest, "scenarios")
        if os.path.isdir(final):  # --overwrite: the old scenarios go with the old report
            shutil.rmtree(final)
        os.chmod(tmp, 0o755)
        os.replace(tmp, final)
    finally:
        if os.path.isdir(tmp):
            shutil.rmtree(tmp)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            if not isinstance(v, dict):
                print(f"{k}: {v}")
    return 0


def _run(args, dest: str, scen_dir: str) -> dict:
    import jax

    from jspartan import falsify as F
    from jspartan import falsify_report as R
    from jspartan import perturb as PT
    from jspartan import scenario as SC

    log = None if args.json else print
    cl, variables = _loop(args)
    methods = ("gradient", "random") if args.budget == "both" else (args.budget,)
    replay = F.replayer(cl, variables)
    t0 = time.time()
    searcher = F.Searcher(cl, args.lr, variables)
    nom = searcher.nominal(args.episodes, args.seed, args.batch)
    results, confirmed, all_res, worst = {}, {}, {}, None
    for m in methods:
        t = time.time()
        res = searcher.search(m, args.episodes, args.steps, args.seed, args.batch, log)
        res["wall_s"] = time.time() - t
        all_res[m] = res
        confirmed[m], w = _save(cl, args, m, res, scen_dir, replay, log)
        results[m] = _method_summary(res, confirmed[m])
        if w is not None and (worst is None or w[0] < worst[0]):
            worst = w
    if worst is None:  # no finding: save the closest evaluation as the regression case
        m = min(all_res, key=lambda k: all_res[k]["best_d"].min())
        e = int(np.argmin(all_res[m]["best_d"]))
        z = jax.tree_util.tree_map(operator.itemgetter(e), all_res[m]["best_z"])
        pert = PT.from_unit(z)
        s, traj = replay(F.episode_key(args.seed, e), pert)
        name = f"{m}_closest_{e:04d}.json"
        SC.write(os.path.join(scen_dir, name),
                 SC.make(args.seed, e, _loop_settings(cl, args), pert, s, "closest", m))  # fmt: skip
        worst = (float(s["min_distance_m"]), e, traj.distance, name)
    _, nom_traj = replay(F.episode_key(args.seed, worst[1]), PT.zeros())
    out = R.summary(results, nom, cl, args, worst, time.time() - t0, jax.devices()[0].device_kind)
    with files.atomic_path(os.path.join(dest, "distance.png")) as tmp:
        R.plot_distance(worst[2], nom_traj.distance, cl.ctrl_dt, cl.mpc.d_s, worst[3], tmp)
    files.atomic_write_bytes(os.path.join(dest, "report.md"), R.markdown(out, confirmed).encode())
    files.atomic_write_bytes(os.path.join(dest, "summary.json"), json.dumps(out, indent=1).encode())
    return out

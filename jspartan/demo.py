"""``jspartan demo``: what the shipped models do, then a small run of your own.

Stages (each writes under ``--out``, default ``jspartan-demo/``), reported in
``report.md`` with each figure next to the paper's:

1. **Shipped models on default episodes**: the shipped unified SPARTAN network
   (:mod:`jspartan.weights`) on the shipped evaluation set (held-out episodes of the
   default dataset it was trained on, :mod:`jspartan.data.evalset`), rendered here:
   phase accuracy, the online phase output raw and causally smoothed
   (:mod:`jspartan.models.phase_filter`), anticipation, triplets; phase ribbons, a
   contact sheet and a time-lapse MP4.
2. **Shipped closed loop**: adversarial SARAS handover episodes with the shipped
   EdSkResNet as perception (supervisor + MPC): success and the smallest instrument
   distance against the safety distance d_s; Fig.-8-style plot and an MP4.
3. **Train your own** (a minute-long example, not the shipped models): a small
   SPARTAN dataset generated here, its statistics, a short training of the unified
   network and its evaluation, and the commands of the real runs.

On a machine where JAX sees a GPU, stage 3 uses the full-size defaults; ``--quick``
keeps everything tiny (the CI smoke test: one evaluation episode, short loops).
"""

from __future__ import annotations

import json
import os
import time

import jax
import numpy as np

from common.errors import UserError
from jspartan import files
from jspartan.config import load_config

# Each stage imports the heavy modules it runs (training, the closed loop, the video
# export: seconds to import) itself, so `--help` and a run of some stages do not pay for all.


def add_arguments(p):
    p.add_argument("--out", default="jspartan-demo", help="output directory")
    p.add_argument(
        "--quick",
        action="store_true",
        help="tiny sizes, splat frames for training (smoke test, ~4 min on CPU)",
    )
    p.add_argument("--full", action="store_true", help="full-size defaults even without a GPU")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="run in a non-empty --out (finished stages resume, reports and videos are replaced)",
    )


def _variant(args) -> str:
    if args.quick:
        return "tiny"
    if args.full or jax.devices()[0].platform != "cpu":
        return "default"
    return "demo"


def contact_sheet(ep: dict, path: str, fps: float, n: int = 12, size: int = 128) -> None:
    """A grid of ``n`` rendered frames spread over episode ``ep`` (stored states and labels
    at ``fps``) with phase and labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sims import render as RD
    from sims import vocab

    t_idx = np.linspace(0, len(ep["phase"]) - 1, n).astype(int)
    frames = {k: jax.numpy.asarray(ep[k][t_idx]) for k in ("ring_pos", "ring_quat", "tip", "grip")}
    params = RD.nominal_render_params()
    imgs = jax.jit(jax.vmap(lambda f: RD.render(f, params, size, size)))(frames)
    imgs = np.asarray(imgs)
    cols = 4
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3.2 * rows))
    for ax, img, t in zip(axes.ravel(), imgs, t_idx):
        ax.imshow(img)
        ax.set_axis_off()
        lab = []
        for arm, name in ((0, "L"), (1, "R")):
            v, g = int(ep["verb"][t, arm]), int(ep["target"][t, arm])
            lab.append(
                f"{name}: "
                + ("idle" if v == vocab.NULL_VERB else f"{vocab.VERBS[v]} {vocab.TARGETS[g]}")
            )
        ax.set_title(f"t={t / fps:.0f}s phase {int(ep['phase'][t])}\n" + "\n".join(lab), fontsize=7)
    for ax in axes.ravel()[n:]:
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _ribbons_and_sheet(out, report, res, es, quick):
    """Plots of the shipped network's predictions on the evaluation set."""
    from training.evaluate import save_predictions
    from training.results import plots

    base = os.path.join(out, "shipped")
    save_predictions(
        os.path.join(base, "runs", "spartan_s0", "predictions.npz"), res["predictions"]
    )
    pngs = plots(base, {})
    ep = es["episodes"][0]
    sheet = os.path.join(out, "contact_sheet.png")
    with files.atomic_path(sheet) as tmp:
        contact_sheet(ep, tmp, fps=float(es["meta"]["label_hz"]))
    from sims.export_video import render_video_mujoco

    n = 20 if quick else 120  # 1 Hz states: two minutes of the episode
    frames = {k: ep[k][:n] for k in ("ring_pos", "ring_quat", "tip", "grip")}
    video = os.path.join(out, "episode0.mp4")
    w, h = (180, 144) if quick else (360, 288)
    with files.atomic_path(video) as tmp:  # 1 Hz states shown at 10 per second: 10x speed
        render_video_mujoco(frames, tmp, width=w, height=h, fps=20, src_dt=0.1)
    for png in pngs:
        report.append(f"![{os.path.basename(png)}]({os.path.relpath(png, out)})")
    report.append(
        "\n![contact sheet](contact_sheet.png)\n\n"
        f"Time-lapse (10x) of the first {n} s of evaluation episode {ep['index']}: "
        "[episode0.mp4](episode0.mp4)\n"
    )


def _fmt(v, key=""):
    """A figure for the report: fractions and minutes to 3 decimals, 0-100 scores to 1."""
    if not isinstance(v, float):
        return str(v)
    return f"{v:.1f}" if ("edit" in key or "F1" in key or "(mm)" in key) else f"{v:.3f}"


PAPER_SPARTAN = {  # SPARTAN paper, Table 4 ("Ours", real dVRK videos, 41/5 split)
    "phase_accuracy": "0.63",
    "ant_wMAE": "0.34",
    "mAP_v": "0.44",
    "mAP_t": "0.36",
    "mAP_ivt": "0.40",
}
MEANING = {
    "phase_accuracy": "fraction of 1 Hz frames whose phase (of 6) is right, per episode",
    "phase_accuracy_smoothed": "the same for the causally smoothed phase output",
    "phase_edit": "segment order without flicker, 0-100 (100: the six phases once each, in order)",
    "phase_edit_smoothed": "the same for the smoothed output (what a robot reading it sees)",
    "phase_F1@10": "segments matched at >= 10 % overlap, 0-100",
    "phase_F1@10_smoothed": "the same for the smoothed output",
    "ant_wMAE": "error of the time to each next phase, minutes (horizon 2 min)",
    "mAP_v": "per-arm verb recognition, mean AP",
    "mAP_t": "per-arm target recognition, mean AP",
    "mAP_ivt": "full <instrument, verb, target> triplets, mean AP",
}


def stage_shipped(args, out, report, **_):
    """The shipped unified network on the shipped evaluation set."""
    from jspartan import weights
    from jspartan.data import evalset
    from training.evaluate import evaluate_eval_set

    path = weights.shipped_eval_path()
    missing = [k for k in weights.KINDS if not os.path.exists(weights.shipped_path(k))]
    if missing or not os.path.exists(path):
        what = ", ".join(missing + ([] if os.path.exists(path) else ["evaluation set"]))
        raise UserError(
            f"this install has no shipped {what} (jspartan/weights/): reinstall jspartan, "
            "or train them with `jspartan results --scale ship --out DIR`"
        )
    if args.quick:  # one short episode: the smoke test checks the path, not the figures
        quick = os.path.join(out, "eval-quick.npz")
        evalset.write_subset(quick, evalset.read(path), n_episodes=1, n_frames=40)
        path = quick
    t0 = time.time()
    res = evaluate_eval_set(path)
    es = evalset.read(path)
    w = weights.load(weights.shipped_path("spartan"))
    m = w.config.model
    report.append("## 1. Shipped models on default-distribution episodes\n")
    report.append(
        f"`jspartan eval --json` (no --workdir, no --data: the shipped unified network on the "
        f"shipped evaluation set, {time.time() - t0:.0f} s). The set holds episodes "
        f"{res['eval_set']['episodes']} (users {res['eval_set']['users']}) of the default "
        f"dataset (`configs/spartan.py`: six-minute episodes of 15 simulated users), the test "
        "split that the network's training never saw; their stored states are rendered here "
        f"at {m.image_size[0]}x{m.image_size[1]}. The network: ResNet-18 at "
        f"{m.num_filters} filters, d = {m.d_model}, step {w.info.get('step', '?')} of its "
        'training (docs/RESULTS.md, "Shipped models"). The phase output is read online; '
        "*smoothed* is the causal HMM filter over the six ordered phases, calibrated on the "
        "training episodes (same latency: a 6x6 product per frame).\n"
    )
    report.append("| figure | shipped network | paper (real dVRK) | what it means |")
    report.append("|---|---|---|---|")
    for k, meaning in MEANING.items():
        if res.get(k) is not None:
            report.append(f"| {k} | {_fmt(res[k], k)} | {PAPER_SPARTAN.get(k, '-')} | {meaning} |")
    report.append(
        f"\n({res['test_frames']} frames of {res['test_episodes']} episodes; the paper's "
        "numbers are on real videos, ours on simulated ones: a reference, not a like-for-like "
        "comparison.)\n"
    )
    _ribbons_and_sheet(out, report, res, es, args.quick)
    return {"shipped": res}


def stage_closed_loop(args, out, report, **_):
    """Adversarial closed-loop handover episodes with the shipped EdSkResNet."""
    from jspartan import loop as L

    on_cpu = jax.devices()[0].platform == "cpu"
    n = 4 if args.quick else 16
    lo = os.path.join(out, "closed-loop")
    argv = ["--episodes", str(n), "--perception", "model", "--out", lo, "--json", "--overwrite"]
    if on_cpu:  # MJX ticks of many scenes are slow on CPU: the kinematic stand-in physics
        argv += ["--physics", "kinematic"]
    if args.quick:
        argv += ["--episode-s", "20"]
    t0 = time.time()
    summary = _closed_loop_summary(argv)
    d_s = float(L.default_config().mpc.d_s)
    report.append("## 2. Shipped closed loop: perception, supervisor and MPC\n")
    report.append(
        f"`jspartan closed-loop {' '.join(argv)}` (no --workdir: the shipped EdSkResNet; "
        f"{time.time() - t0:.0f} s"
        + (", kinematic stand-in physics on CPU" if on_cpu else "")
        + "). Each episode: a scripted surgeon hands a ring over, adversarially (sudden moves "
        "toward the assistant); the assistant arm follows the supervisor's goal with its "
        "speed bounded by the network's confidence and its instrument kept d_s from the "
        "surgeon's by the MPC.\n"
    )
    dmin = summary.get("min_distance_m")
    report.append("| figure | value | paper | what it means |\n|---|---|---|---|")
    rows = [
        ("success_rate", summary.get("success_rate"), "all trials",
         "handovers completed (ring dropped on its square)"),
        ("min_distance (mm)", None if dmin is None else 1e3 * dmin, f">= d_s = {1e3 * d_s:g}",
         "smallest instrument-to-instrument distance over all episodes"),
        ("below_d_s_ticks", summary.get("below_d_s_ticks"), "0",
         "control ticks (50 Hz) on which the distance, checked at 8 points along the "
         "tick's path, fell below d_s; none is excused"),
        ("velocity_violations", summary.get("velocity_violations"), "0",
         "commands faster than the bound their state states (alpha * u_max, or the "
         "evasion bound)"),
        ("completion_s_median", summary.get("completion_s_median"), "-",
         "median time to complete a handover, s"),
        ("user_input_events", summary.get("user_input_events"), "-",
         "stops for low confidence (the supervisor's UserInput state)"),
    ]  # fmt: skip
    for name, v, paper, meaning in rows:
        if v is not None:
            report.append(f"| {name} | {_fmt(v, name)} | {paper} | {meaning} |")
    if dmin is not None:
        verdict = "kept" if dmin >= d_s else "**not kept**"
        report.append(
            f"\nSafety distance: {verdict} (min {1e3 * dmin:.1f} mm against d_s = "
            f"{1e3 * d_s:g} mm).\n"
        )
    for f in ("fig8.png",):
        if os.path.exists(os.path.join(lo, f)):
            report.append(f"![{f}](closed-loop/{f})")
    if os.path.exists(os.path.join(lo, "episode.mp4")):
        report.append(
            "\nVideo of one closed-loop episode: [closed-loop/episode.mp4](closed-loop/episode.mp4)"
        )
    report.append("")
    return {}


def _closed_loop_summary(argv):
    """``jspartan closed-loop ARGV --json`` in this process: its summary dict."""
    import argparse
    import contextlib
    import io

    from jspartan import loop_cli

    p = argparse.ArgumentParser()
    loop_cli.add_arguments(p)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        loop_cli.run(p.parse_args(argv))
    return json.loads(buf.getvalue().strip().splitlines()[-1])


def _own_sets(args) -> list[str]:
    """Overrides of the train-your-own run: a minute of CPU, not a benchmark."""
    if args.quick:  # the CI smoke test: splat frames, the cheap stand-in renderer
        return ["train.renderer=splat"]
    if _variant(args) == "default":
        return []
    return ["episodes=3", "users=3", "train.max_steps=50", "train.log_every=10"]


def stage_train_own(args, out, report, shipped=None, **_):
    """A small dataset, a short training of the unified network and its evaluation."""
    from jspartan.data import dataset as D
    from jspartan.data.generate import generate
    from training.results import plots
    from training.spartan import train_and_evaluate

    variant = _variant(args)
    sets = _own_sets(args)
    cfg = load_config(f"spartan:{variant}", sets)
    base = os.path.join(out, "train-your-own")
    data = os.path.join(base, "data")
    wd = os.path.join(base, "runs", "spartan_s0")  # the layout training.results reads
    t0 = time.time()
    summary = generate(cfg, data, progress=True)
    t_gen = time.time() - t0
    m = D.open_dataset(data)
    frames = [e["frames"] for e in m["episodes"]]
    stats = {"episodes": len(frames), "frames": sum(frames)}
    stats["duration_s_mean"] = float(np.mean(frames)) / float(m["fps"])
    print(json.dumps(stats))
    t0 = time.time()
    res = train_and_evaluate(cfg, wd, data=data, progress=True)
    t_train = time.time() - t0
    pngs = plots(base, {})
    setflags = "".join(" --set " + x for x in sets)
    report.append("## 3. Train your own (a small example, not the shipped models)\n")
    report.append(
        "Everything above used the shipped weights. This section makes a dataset and trains "
        "a network here, at a size that fits a minute of CPU: its figures show that the "
        "pipeline runs, not what the method reaches (that is section 1, and "
        "docs/RESULTS.md).\n"
    )
    report.append(
        f"1. `jspartan generate --task spartan --config configs/spartan.py:{variant}{setflags} "
        f"--out {data}`: {summary['generated']} episodes of {cfg.users} users in {t_gen:.0f} s "
        f"on {summary['device']} (operators at {cfg.sim.speed_scale:g}x the default pace, "
        f"at most {cfg.sim.episode_s_max:g} s, {cfg.render.height}x{cfg.render.width} frames; "
        f"mean episode {stats['duration_s_mean']:.0f} s, {stats['frames']} frames; "
        f"`jspartan stats {data}` for the rest).\n"
        f"2. `jspartan train --config configs/spartan.py:{variant}{setflags} --workdir {wd} "
        f"--data {data}`, then `jspartan eval --workdir {wd} --json` ({t_train:.0f} s, "
        f"{res.get('train', {}).get('steps', '?')} steps).\n"
    )
    report.append("| figure | your network | shipped network (section 1) |\n|---|---|---|")
    shipped = shipped or {}
    for k in ("phase_accuracy", "phase_edit", "phase_edit_smoothed", "ant_wMAE", "mAP_ivt"):
        if res.get(k) is not None:
            report.append(f"| {k} | {_fmt(res[k], k)} | {_fmt(shipped.get(k, '-'), k)} |")
    report.append("")
    for png in pngs:
        report.append(f"![{os.path.basename(png)}]({os.path.relpath(png, out)})")
    report.append(
        "\nThe real runs: `jspartan results --scale cpu --out DIR` (every table of both "
        "papers on this CPU, about two hours), `jspartan results --scale full --out DIR` (on a "
        "GPU), `jspartan results --scale ship --out DIR` (the shipped models, on a GPU); SARAS "
        "alone: `jspartan train --config configs/saras.py --workdir DIR`.\n"
    )
    return {}


STAGES = [
    ("shipped-spartan", stage_shipped),
    ("shipped-closed-loop", stage_closed_loop),
    ("train-your-own", stage_train_own),
]


def _cpu_seconds() -> float:
    """CPU seconds of this process and its finished children (user + system)."""
    import resource

    return sum(
        r.ru_utime + r.ru_stime
        for r in (
            resource.getrusage(resource.RUSAGE_SELF),
            resource.getrusage(resource.RUSAGE_CHILDREN),
        )
    )


def run(args):
    out = args.out
    files.check_output_dir(out, "--out")
    if os.path.isdir(out) and os.listdir(out) and not args.overwrite:
        raise UserError(
            f"--out '{out}' is not empty: choose a new folder, or pass --overwrite to reuse it"
        )
    os.makedirs(out, exist_ok=True)
    report = [
        f"# jspartan demo report\n\nDevice: {jax.devices()[0].device_kind} "
        f"({jax.devices()[0].platform}), variant `{_variant(args)}`, {time.strftime('%Y-%m-%d %H:%M')}.\n"
    ]
    ctx = {}
    t0, c0 = time.time(), _cpu_seconds()
    for name, fn in STAGES:
        print(f"== demo stage: {name}", flush=True)
        t1 = time.time()
        ctx.update(fn(args, out, report, **ctx) or {})
        print(f"== {name}: {time.time() - t1:.0f} s", flush=True)
    report.append(
        f"\nTotal demo time: {time.time() - t0:.0f} s wall, {_cpu_seconds() - c0:.0f} CPU s "
        f"({os.cpu_count()} cores).\n"
    )
    files.atomic_write_bytes(os.path.join(out, "report.md"), "\n".join(report).encode())
    print(f"report: {os.path.join(out, 'report.md')}")
    return 0

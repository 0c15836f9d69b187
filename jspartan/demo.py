"""``jspartan demo``: the whole pipeline on an embedded default, for a new user.

Stages (each writes under ``--out``, default ``jspartan-demo/``), reported in
``report.md``:

1. generate a small SPARTAN dataset (batched MJX rollouts) and print its stats;
2. a contact sheet PNG of one episode (jittable renderer) and an MP4 of it
   (MuJoCo's OpenGL renderer, 30 fps interpolated);
3. brief two-stage training of the unified SPARTAN network and its evaluation;
4. SARAS recordings and LOSO EdSkResNet action segmentation (with ablations);
5. 64 closed-loop handover episodes with the trained EdSkResNet as perception
   (supervisor + MPC), with the Fig.-8-style plot and an MP4;
6. the shipped cpu-scale models (:mod:`jspartan.weights`, trained by
   ``jspartan results --scale cpu``): the unified network evaluated on the demo
   dataset's test episodes and 32 closed-loop episodes with the shipped
   EdSkResNet (skipped with ``--quick``, or when the install has no weights).

On a machine where JAX sees a GPU the same command uses the full-size
defaults; ``--quick`` keeps everything tiny (the CI smoke test).
"""

from __future__ import annotations

import json
import os
import time

import jax
import numpy as np

from jspartan import files
from jspartan.config import load_config
from jspartan.errors import UserError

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


def contact_sheet(root: str, index: int, path: str, n: int = 12, size: int = 128) -> None:
    """A grid of ``n`` rendered frames spread over episode ``index`` with phase and labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jspartan.data import dataset as D
    from sims import render as RD
    from sims import vocab

    ep = D.read_episode(root, index)
    t_idx = np.linspace(0, len(ep["phase"]) - 1, n).astype(int)
    frames = {k: jax.numpy.asarray(ep[k][t_idx]) for k in ("ring_pos", "ring_quat", "tip", "grip")}
    params = RD.nominal_render_params()
    imgs = jax.jit(jax.vmap(lambda f: RD.render(f, params, size, size)))(frames)
    imgs = np.asarray(imgs)
    cols = 4
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3.2 * rows))
    fps = 10.0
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
        ax.set_title(f"t={t / fps:.1f}s phase {int(ep['phase'][t])}\n" + "\n".join(lab), fontsize=7)
    for ax in axes.ravel()[n:]:
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def stage_dataset(args, out, report, **_):
    from jspartan.data.generate import generate
    from jspartan.data.stats import dataset_stats
    from sims.export_video import render_video_mujoco

    cfg = load_config(f"spartan:{_variant(args)}")
    data = os.path.join(out, "spartan-data")
    t0 = time.time()
    summary = generate(cfg, data, progress=True)
    stats = dataset_stats(data)
    print(
        json.dumps(
            {k: stats[k] for k in ("episodes", "frames", "duration_s_mean", "distinct_triplets")}
        )
    )
    sheet = os.path.join(out, "contact_sheet.png")
    with files.atomic_path(sheet) as tmp:
        contact_sheet(data, 0, tmp)
    from jspartan.data import dataset as D

    ep = D.read_episode(data, 0)
    seconds = min(len(ep["phase"]), 300 if not args.quick else 30)
    frames = {k: ep[k][:seconds] for k in ("ring_pos", "ring_quat", "tip", "grip")}
    video = os.path.join(out, "episode0.mp4")
    w, h = (360, 288) if not args.quick else (180, 144)
    with files.atomic_path(video) as tmp:
        render_video_mujoco(frames, tmp, width=w, height=h, fps=30)
    report.append("## SPARTAN dataset\n")
    report.append(
        f"`jspartan generate --config configs/spartan.py:{_variant(args)} --out {data}` "
        f"({summary['generated']} episodes generated in {time.time() - t0:.0f} s on {summary['device']}).\n"
    )
    report.append(
        f"Demo scale: {cfg.episodes} episodes of {cfg.users} users, at most "
        f"{cfg.sim.episode_s_max:g} s each, operators {cfg.sim.speed_scale:g}x the default "
        f"pace (two-handed overlap level {cfg.sim.bimanual:g}, pauses x{cfg.sim.pause_scale:g}), "
        f"{cfg.render.height}x{cfg.render.width} frames; the benchmark's default is "
        "`configs/spartan.py` (46 six-minute episodes of 15 users).\n"
    )
    report.append("| statistic | value |\n|---|---|")
    for k in (
        "episodes",
        "users",
        "frames",
        "duration_s_mean",
        "phases_in_order",
        "episodes_complete",
        "distinct_triplets",
        "triplet_duration_s_p5",
        "triplet_duration_s_p95",
    ):
        v = stats[k]
        report.append(f"| {k} | {v:.3g} |" if isinstance(v, float) else f"| {k} | {v} |")
    for k, v in stats["complexity"].items():
        report.append(
            f"| complexity.{k} | {v:.3g} |" if isinstance(v, float) else f"| complexity.{k} | {v} |"
        )
    report.append(
        "\n![contact sheet](contact_sheet.png)\n\nVideo of episode 0: [episode0.mp4](episode0.mp4)\n"
    )
    return {"spartan_data": data, "spartan_cfg": cfg}


def _fmt(v):
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def stage_spartan_train(args, out, report, spartan_data=None, **_):
    """Trains the unified network briefly on the demo dataset and evaluates it."""
    from training.spartan import train_and_evaluate

    variant = _variant(args)
    # --quick (the CI smoke test) trains on splat frames, the cheap stand-in renderer: the
    # ray caster inside the train step is a third of this stage's CPU compile.
    sets = ["train.renderer=splat"] if args.quick else []
    cfg = load_config(f"spartan:{variant}", sets)
    base = os.path.join(out, "spartan")
    wd = os.path.join(base, "runs", "spartan_s0")  # the layout training.results reads
    t0 = time.time()
    res = train_and_evaluate(cfg, wd, data=spartan_data, progress=True)
    from training.results import plots

    pngs = plots(base, {})
    keys = ("phase_accuracy", "wMAE", "inMAE", "oMAE", "mAP_v", "mAP_t", "mAP_vt", "mAP_ivt")
    flat = _flatten(res)
    report.append("## SPARTAN: unified network (short demo training)\n")
    report.append(
        f"`jspartan train --config configs/spartan.py:{variant}{''.join(' --set ' + x for x in sets)} "
        f"--workdir {wd} --data {spartan_data}` "
        f"then `jspartan eval --workdir {wd} --json` ({time.time() - t0:.0f} s). "
        "Demo-sized: far from the paper's schedule; see docs/RESULTS.md for real runs.\n"
    )
    report.append("| metric | value |\n|---|---|")
    for k in keys:
        hits = [fk for fk in flat if fk.split(".")[-1] == k]
        if hits:
            report.append(f"| {k} | {_fmt(flat[hits[0]])} |")
    for png in pngs:
        report.append(f"![{os.path.basename(png)}]({os.path.relpath(png, out)})")
    report.append("")
    return {"spartan_workdir": wd}


def _flatten(d, prefix=""):
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif isinstance(v, (int, float)):
            out[f"{prefix}{k}"] = v
    return out


def stage_saras(args, out, report, **_):
    """SARAS recordings and LOSO action segmentation (EdSkResNet and its ablations)."""
    from training.saras import train_and_evaluate

    variant = "tiny" if args.quick else ("default" if _variant(args) == "default" else "demo")
    cfg = load_config(f"saras:{variant}")
    wd = os.path.join(out, "saras-train")
    t0 = time.time()
    res = train_and_evaluate(cfg, wd, log=lambda *a, **k: None)
    report.append("## SARAS: action segmentation, leave-one-sample-out\n")
    report.append(
        f"`jspartan train --config configs/saras.py:{variant} --workdir {wd}` ({time.time() - t0:.0f} s).\n"
    )
    cols = ("accuracy", "edit", "F1@10", "F1@25", "F1@50")
    report.append("| model | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols))
    for name, row in (res.get("rows") or {}).items():
        sel = row.get("val_selected", row)
        mean, std = sel.get("mean", {}), sel.get("std", {})
        report.append(
            f"| {name} | "
            + " | ".join(
                f"{mean.get(c, float('nan')):.1f} ± {std.get(c, float('nan')):.1f}" for c in cols
            )
            + " |"
        )
    report.append(
        "\n(mean ± std over leave-one-out folds; checkpoint chosen on held-out training data)\n"
    )
    for png in ("confusion.png", "ribbons.png"):
        if os.path.exists(os.path.join(wd, png)):
            report.append(f"![{png}](saras-train/{png})")
    report.append("")
    return {"saras_workdir": wd, "saras_variant": variant}


def stage_closed_loop(args, out, report, saras_workdir=None, saras_variant="demo", **_):
    """64 closed-loop handover episodes with the trained EdSkResNet as perception."""
    on_cpu = jax.devices()[0].platform == "cpu"
    n = 4 if args.quick else 64
    lo = os.path.join(out, "closed-loop")
    argv = [
        "--episodes",
        str(n),
        "--perception",
        "model",
        "--workdir",
        saras_workdir or "",
        "--config",
        f"saras:{saras_variant}",
        "--out",
        lo,
        "--json",
        "--overwrite",
    ]
    if on_cpu:  # MJX ticks of many scenes are slow on CPU: the kinematic stand-in physics
        argv += ["--physics", "kinematic"]
    if args.quick:
        argv += ["--episode-s", "20"]
    t0 = time.time()
    summary = _closed_loop_summary(argv)
    report.append("## Closed loop: perception, supervisor and MPC\n")
    report.append(
        f"`jspartan closed-loop {' '.join(argv)}` ({time.time() - t0:.0f} s"
        + (", kinematic stand-in physics on CPU" if on_cpu else "")
        + ").\n"
    )
    report.append("| figure | value |\n|---|---|")
    for k in (
        "success_rate",
        "completion_s_median",
        "completion_s_p95",
        "min_distance_m",
        "velocity_violations",
        "distance_violations",
        "error_events",
        "user_input_events",
    ):
        if k in summary:
            report.append(f"| {k} | {_fmt(summary[k])} |")
    for f in ("fig8.png",):
        if os.path.exists(os.path.join(lo, f)):
            report.append(f"\n![{f}](closed-loop/{f})")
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


def stage_shipped(args, out, report, spartan_data=None, **_):
    """The shipped cpu-scale networks on the demo's own data and in the closed loop."""
    from jspartan import weights

    missing = [k for k in weights.KINDS if not os.path.exists(weights.shipped_path(k))]
    report.append("## Shipped models (cpu scale)\n")
    if args.quick or missing:
        why = "--quick" if args.quick else f"this install has no {', '.join(missing)} weights"
        report.append(f"Skipped ({why}).\n")
        return {}
    from training.evaluate import evaluate_shipped

    t0 = time.time()
    res = evaluate_shipped(spartan_data)
    report.append(
        f"`jspartan eval --data {spartan_data} --json` (no --workdir: the shipped unified "
        f"network, {time.time() - t0:.0f} s). The demo's episodes are quicker and two-handed, "
        "outside the default data the network was trained on; its benchmark figures are in "
        "docs/RESULTS.md.\n"
    )
    flat = _flatten(res)
    report.append("| metric | value |\n|---|---|")
    for k in ("phase_accuracy", "ant_wMAE", "mAP_ivt"):
        hits = [fk for fk in flat if fk.split(".")[-1] == k]
        if hits:
            report.append(f"| {k} | {_fmt(flat[hits[0]])} |")
    lo = os.path.join(out, "closed-loop-shipped")
    argv = ["--episodes", "32", "--perception", "model", "--out", lo, "--json", "--overwrite"]
    argv += ["--no-video"]
    if jax.devices()[0].platform == "cpu":
        argv += ["--physics", "kinematic"]
    t0 = time.time()
    summary = _closed_loop_summary(argv)
    report.append(
        f"\n`jspartan closed-loop {' '.join(argv)}` (the shipped EdSkResNet, "
        f"{time.time() - t0:.0f} s).\n"
    )
    report.append("| figure | value |\n|---|---|")
    for k in ("success_rate", "min_distance_m", "velocity_violations", "distance_violations"):
        if k in summary:
            report.append(f"| {k} | {_fmt(summary[k])} |")
    report.append("")
    return {}


STAGES = [
    ("dataset", stage_dataset),
    ("spartan-train", stage_spartan_train),
    ("saras", stage_saras),
    ("closed-loop", stage_closed_loop),
    ("shipped-models", stage_shipped),
]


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
    t0 = time.time()
    for name, fn in STAGES:
        print(f"== demo stage: {name}", flush=True)
        t1 = time.time()
        ctx.update(fn(args, out, report, **ctx) or {})
        print(f"== {name}: {time.time() - t1:.0f} s", flush=True)
    report.append(f"\nTotal demo time: {time.time() - t0:.0f} s.\n")
    files.atomic_write_bytes(os.path.join(out, "report.md"), "\n".join(report).encode())
    print(f"report: {os.path.join(out, 'report.md')}")
    return 0

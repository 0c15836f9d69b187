"""``jspartan results --scale cpu|tiny|full|ship --out DIR``: every result of both papers, resumably.

``--scale ship`` trains only the shipped models (:mod:`jspartan.weights`): the unified
network at the cpu scale's size with the full schedule (``configs/spartan.py:ship``) and
the EdSkResNet likewise (``configs/saras.py:ship``), on a GPU in minutes, and writes
``OUT/weights/`` (both networks in float16 storage, the unified network's phase filter in
its info, and ``spartan_eval.npz``, the evaluation set of its test episodes): the files to
copy into ``jspartan/weights/``.

Stages (:class:`training.stages.StageRunner`; a finished stage is skipped on a
rerun, a killed one starts again and resumes from its own checkpoints):

1. ``data_spartan``, ``data_saras``: the SPARTAN dataset of the scale's config
   (default: 46 episodes, 15 users; ``--data DIR`` uses an existing one) and the
   15 SARAS recordings.
2. ``frame_cache``: SPARTAN label-rate frames rendered once per augmentation
   draw (:mod:`training.frame_cache`; scales whose config sets
   ``train.cache_draws``).
3. ``spartan_<row>_s0`` for the rows prior, frame_only, spartan (the unified
   network) on the paper's 41/5 split, then ``spartan_users_s0`` (the unified
   network, leave users out).
4. ``saras_frame_rows`` (kClass, ResNet, sResNet) and ``saras_edsk``
   (skResNet, EdSkResNet and its 0.5 s / 1.0 s look-ahead rows): LOSO.
5. ``closed_loop_<model|oracle|noisy>``: adversarial handover episodes with the
   trained EdSkResNet, the ground-truth perception and the noisy one, from the
   same seeds.
6. ``spartan_<row>_s1``, ``..._s2``: more seeds while the time budget allows
   (a stage whose predicted time, its seed-0 time, would end past the budget
   is recorded as skipped).
7. ``weights``: the unified network (seed 0) and the kept EdSkResNet as
   safetensors (``OUT/weights/``, the files :mod:`jspartan.weights` ships).
8. ``report``: ``OUT/results.json``, ``OUT/tables.md``, ``OUT/plots/``.

``results.json`` holds ``spartan.<prior|frame_only|unified>.<metric>`` (means
over the seeds run; accuracies as fractions, anticipation errors in minutes),
``saras.<row>.<accuracy|edit|F1@10|F1@25|F1@50>`` (LOSO means, validation-
selected; accuracy as a fraction, edit and F1 0-100 as in the papers),
``closed_loop.<model|oracle|noisy>.<success_rate|velocity_violations|
distance_violations_feasible|...>``, every run's full metrics under
``*_runs``, and ``commit``, ``machine``, ``date``, ``stages_s``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
from dataclasses import dataclass, field

from common import platforms
from common.errors import UserError

# A command module: `jspartan` imports it to build the parser, so jax and the computing
# modules (heavy: seconds to import) are imported inside the functions that run the
# command, and `--help` stays fast.

RUN_FILE = "run.json"
SPARTAN_ROWS = ("prior", "frame_only", "spartan")
ROW_NAMES = {"prior": "prior", "frame_only": "frame_only", "spartan": "unified"}
SPARTAN_KEYS = {  # results.json name -> eval.json name
    "phase_accuracy": "phase_accuracy",
    "phase_precision": "phase_precision",
    "phase_recall": "phase_recall",
    "phase_jaccard": "phase_jaccard",
    "inMAE": "ant_inMAE",
    "oMAE": "ant_oMAE",
    "wMAE": "ant_wMAE",
    "mAP_v": "mAP_v",
    "mAP_t": "mAP_t",
    "mAP_vt": "mAP_vt",
    "mAP_ivt": "mAP_ivt",
    # The online phase output, raw and causally smoothed (jspartan.models.phase_filter).
    "phase_edit": "phase_edit",
    "phase_F1@10": "phase_F1@10",
    "phase_accuracy_smoothed": "phase_accuracy_smoothed",
    "phase_edit_smoothed": "phase_edit_smoothed",
    "phase_F1@10_smoothed": "phase_F1@10_smoothed",
}
SARAS_FRAME_ROWS = ("kClass", "ResNet", "sResNet")
SARAS_ROWS = ("kClass", "ResNet", "sResNet", "skResNet", "EdSkResNet")
SARAS_KEYS = ("accuracy", "edit", "F1@10", "F1@25", "F1@50")
LOOKAHEAD_S = (0.5, 1.0)
PERCEPTIONS = ("model", "oracle", "noisy")
TASKS = ("spartan", "saras", "closed_loop")


@dataclass(frozen=True)
class Scale:
    """One size of the whole run: configs, overrides, seeds, closed-loop size, budget."""

    spartan: str
    saras: str
    spartan_set: tuple[str, ...] = ()
    saras_set: tuple[str, ...] = ()
    extra_seeds: tuple[int, ...] = (1, 2)
    loop_episodes: int = 256
    loop_batch: int = 8
    loop_physics: str = "mjx"
    loop_episode_s: float = 0.0  # 0: the closed loop's default
    budget_min: float = 0.0  # 0: no budget (every seed runs)
    predicted_s: dict = field(default_factory=dict)  # stage -> predicted seconds (ETA)
    tasks: tuple[str, ...] = TASKS  # the default of --tasks
    spartan_rows: tuple[str, ...] = SPARTAN_ROWS  # Table 4 rows trained (seed 0)
    users_split: bool = True  # also the unified network on the leave-users-out split
    lookahead_s: tuple[float, ...] = LOOKAHEAD_S  # Table II rows
    ship: bool = False  # weights stage: float16 storage and the evaluation set (shipping)


SCALES = {
    "full": Scale("spartan:default", "saras:default", loop_episodes=1024, loop_batch=0),
    # The 2-core CPU scale; the budget arithmetic is in docs/RESULTS.md.
    "cpu": Scale(
        "spartan:cpu",
        "saras:cpu",
        loop_episodes=256,
        loop_batch=16,
        loop_physics="kinematic",
        budget_min=150.0,
        predicted_s={
            "data_spartan": 1200,  # MuJoCo C physics (sim.physics=auto on CPU)
            "data_saras": 300,
            "frame_cache": 160,
            "spartan_prior_s0": 20,
            "spartan_frame_only_s0": 600,
            "spartan_spartan_s0": 1020,
            "spartan_users_s0": 1020,
            "saras_frame_rows": 720,
            "saras_edsk": 840,
            "closed_loop_model": 480,
            "closed_loop_oracle": 240,
            "closed_loop_noisy": 240,
            "weights": 10,
            "report": 30,
        },
    ),
    # The shipped models: the cpu scale's network sizes, full schedules, on a GPU.
    "ship": Scale(
        "spartan:ship",
        "saras:ship",
        extra_seeds=(),
        tasks=("spartan", "saras"),
        spartan_rows=("spartan",),
        users_split=False,
        lookahead_s=(),
        ship=True,
    ),
    # Tests: everything end to end in a couple of CPU minutes.
    "tiny": Scale(
        "spartan:tiny",
        "saras:tiny",
        spartan_set=("train.renderer=splat", "train.cache_draws=2"),
        extra_seeds=(),
        loop_episodes=2,
        loop_batch=2,
        loop_physics="kinematic",
        loop_episode_s=2.0,
    ),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scale", choices=sorted(SCALES), default="cpu", help="size of the run")
    p.add_argument("--out", required=True, help="results directory (created; reruns resume)")
    p.add_argument(
        "--tasks",
        default=None,
        help=f"comma-separated subset of {','.join(TASKS)} (default: all; --scale ship: "
        "spartan,saras)",
    )
    p.add_argument(
        "--budget-min",
        type=float,
        default=None,
        help="wall budget for the optional seeds (default: the scale's; 0: no budget)",
    )
    p.add_argument(
        "--data",
        default=None,
        help="an existing SPARTAN dataset to use instead of generating OUT/spartan/data",
    )
    p.add_argument("--quiet", action="store_true", help="only the per-stage progress lines")


# ----------------------------------------------------------------------------- helpers
def _claim(out: str, scale: str) -> None:
    """Refuses an --out that is not (or not yet) a results directory of this scale."""
    path = os.path.join(out, RUN_FILE)
    if os.path.exists(out) and not os.path.isdir(out):
        raise UserError(f"--out '{out}' is a file: choose a directory")
    if os.path.exists(path):
        with open(path) as f:
            old = json.load(f).get("scale")
        if old != scale:
            raise UserError(
                f"'{out}' holds a --scale {old} run: rerun with --scale {old} or choose a new --out"
            )
        return
    if os.path.isdir(out) and any(not n.startswith(".") for n in os.listdir(out)):
        raise UserError(
            f"'{out}' exists and is not a `jspartan results` directory: choose a new or empty --out"
        )
    from jspartan.files import atomic_write_bytes

    atomic_write_bytes(path, json.dumps({"scale": scale}, indent=1).encode())


def commit() -> dict:
    """The git commit of the installed source (and whether its tree had changes)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        sha = subprocess.run(
            ["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return {"sha": sha, "dirty": bool(dirty)}
    except (OSError, subprocess.CalledProcessError):
        return {"sha": None, "dirty": None}


def machine() -> dict:
    import jax

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    mem = None
    try:
        mem = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError):
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": mem,
        "os": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "device": jax.devices()[0].device_kind,
    }


def _configs(scale: Scale, out: str):
    from jspartan.config import load_config

    sp = load_config(scale.spartan, list(scale.spartan_set))
    sa = load_config(scale.saras, list(scale.saras_set))
    sa.train.dataset = os.path.join(out, "saras", "data")
    return sp, sa


def _spartan_cfg(base, row: str, seed: int, split: str = "paper"):
    cfg = base.copy_and_resolve_references()
    cfg.model.name = row
    cfg.train.seed = seed
    cfg.train.split = split
    return cfg


def _metrics_only(result: dict) -> dict:
    """The scalar metrics of an eval result (no predictions, no per-phase lists)."""
    return {k: v for k, v in result.items() if isinstance(v, (int, float)) or v is None}


# ----------------------------------------------------------------------------- stages
def _stage_data_spartan(cfg, out, data=None):
    from jspartan.data import dataset as D
    from training.spartan import ensure_data

    root = ensure_data(cfg, os.path.join(out, "spartan"), data, progress=False)
    m = D.open_dataset(root)
    return {"dir": root, "episodes": len(m["episodes"])}


def _stage_data_saras(cfg):
    from jspartan.data import dataset as D
    from jspartan.data.generate import generate

    root = cfg.train.dataset
    m = D.read_manifest(root)
    if m is None or len(m["episodes"]) < cfg.episodes:
        gen = cfg.copy_and_resolve_references()
        generate(gen, root, progress=False)
    return {"dir": root, "episodes": len(D.open_dataset(root)["episodes"])}


def _stage_frame_cache(cfg, data):
    from jspartan.data import dataset as D
    from training import frame_cache as FC

    manifest = D.open_dataset(data)
    cache = FC.FrameCache.open(data, cfg, manifest)
    cache.ensure(cfg, data, [e["index"] for e in manifest["episodes"]])
    return {"dir": cache.root, "draws": len(cache.offsets), "offsets": list(cache.offsets)}


def _stage_spartan(cfg, workdir, data):
    from training.spartan import train_and_evaluate

    result = train_and_evaluate(cfg, workdir, data, progress=False)
    return {"workdir": workdir, "metrics": _metrics_only(result), "train": result.get("train")}


def _stage_saras(cfg, workdir, variants, lookahead, log):
    from training.saras import train_and_evaluate

    c = cfg.copy_and_resolve_references()
    c.train.variants = tuple(variants)
    c.train.lookahead_s = tuple(lookahead)
    res = train_and_evaluate(c, workdir, log=log)
    rows = {}
    for name, row in res["rows"].items():
        rows[name] = {
            sel: {k: row[sel][k] for k in ("mean", "std", "median", "median_fold", "folds")}
            for sel in ("val_selected", "test_selected")
        }
    return {"workdir": workdir, "rows": rows, "seconds": res["seconds"]}


def _stage_closed_loop(scale: Scale, saras_spec: str, edsk_workdir: str, perception, dest):

    from jspartan import loop_cli as LC

    args = argparse.Namespace(
        perception=perception,
        physics=scale.loop_physics,
        adversarial=1.0,
        yield_alpha=0.0,
        episode_s=scale.loop_episode_s or None,
        config=saras_spec,
        image_size=0,
        random_weights=False,
        workdir=edsk_workdir,
        seed=0,
    )
    cl, variables = LC.build(args)
    batch = platforms.loop_batch(
        scale.loop_episodes, platforms.current_platform(), scale.loop_batch
    )
    s, traj0 = LC.evaluate(cl, variables, scale.loop_episodes, batch, seed=0)
    agg = LC.aggregate(s)
    agg["distance_violations_feasible"] = agg["distance_violations"]
    agg.update(perception=perception, physics=scale.loop_physics, episode_s=cl.n_ticks * cl.ctrl_dt)
    os.makedirs(dest, exist_ok=True)
    LC.plot_fig8(traj0, cl.ctrl_dt, cl.mpc.u_max, os.path.join(dest, "fig8.png"))
    with open(os.path.join(dest, "summary.json"), "w") as f:
        json.dump(agg, f, indent=1)
    return agg


def _stage_weights(sp_cfg, sa_cfg, out, spartan_wd, edsk_wd, ship=False, data=None):
    """Safetensors of the unified network (seed 0) and the kept EdSkResNet in OUT/weights;
    ``ship``: float16 storage, the phase filter and test-split evaluation set as well."""
    import flax
    import jax
    import numpy as np
    import optax

    from jspartan import weights as JW
    from training import checkpoint as ckpt
    from training import pipeline as PL
    from training.train_state import init_state

    dest = os.path.join(out, "weights")
    written = {}
    if spartan_wd:
        cfg = _spartan_cfg(sp_cfg, "spartan", 0)
        model = PL.build_model(cfg)
        tx = optax.adamw(lambda step: 1e-4, weight_decay=cfg.train.weight_decay)
        template = init_state(model, cfg, jax.random.PRNGKey(0), tx)
        mgr = ckpt.manager(spartan_wd, cfg.train.checkpoint_every, cfg.train.keep_checkpoints)
        state = ckpt.restore(mgr, template)
        mgr.close()
        variables = {"params": state.params, "batch_stats": state.batch_stats}
        path = os.path.join(dest, "spartan.safetensors")
        info = {"step": int(state.step), "workdir": spartan_wd}
        storage = "exact"
        if ship:
            info.update(_ship_extras(cfg, data, spartan_wd, os.path.join(dest, "spartan_eval.npz")))
            written["spartan_eval"] = os.path.join(dest, "spartan_eval.npz")
            storage = "float16"
        JW.save(path, variables, cfg, "spartan", info, storage=storage)
        written["spartan"] = path
    if edsk_wd:
        from jspartan.loop_cli import load_variables

        variables = load_variables(sa_cfg.model, edsk_wd, False)
        variables = jax.tree_util.tree_map(np.asarray, flax.core.unfreeze(variables))
        path = os.path.join(dest, "edskresnet.safetensors")
        storage = "float16" if ship else "exact"
        JW.save(path, variables, sa_cfg, "edskresnet", {"workdir": edsk_wd}, storage=storage)
        written["edskresnet"] = path
    sizes = {k: os.path.getsize(v) for k, v in written.items()}
    if ship and sum(sizes.values()) > JW.PACKAGE_LIMIT_BYTES:
        raise UserError(
            f"the shipped files weigh {sum(sizes.values()) / 2**20:.1f} MB, over the package "
            f"limit of {JW.PACKAGE_LIMIT_BYTES / 2**20:.0f} MB: ship smaller networks"
        )
    out = {"files": written, "bytes": sizes}
    if ship and spartan_wd:
        with open(os.path.join(spartan_wd, "eval.json")) as f:
            ev = json.load(f)
        out["spartan_test"] = {k: ev.get(k) for k in SHIP_KEYS}
    return out


SHIP_KEYS = (
    "phase_accuracy",
    "phase_edit",
    "phase_F1@10",
    "phase_accuracy_smoothed",
    "phase_edit_smoothed",
    "phase_F1@10_smoothed",
    "ant_wMAE",
    "mAP_ivt",
)


def _ship_extras(cfg, data, workdir, eval_path) -> dict:
    """The shipped network's phase filter (its training split's labels) and the evaluation
    set of its test split (written to ``eval_path``)."""
    from jspartan.data import dataset as D
    from jspartan.data import evalset
    from jspartan.data import splits as S
    from training import evaluate as E

    manifest = D.open_dataset(data)
    tc = cfg.train
    sp = S.make_split(manifest, tc.split, tc.split_seed, n_users_out=tc.n_users_out)
    pf = E.fit_phase_filter(cfg, data, manifest, sp["train"])
    meta = evalset.write(eval_path, data, sp["test"])
    return {"phase_filter": pf.to_dict(), "eval_set": meta}


# ----------------------------------------------------------------------------- report
def _mean_std(values):
    import numpy as np

    vals = np.array([v for v in values if v is not None], float)
    if not len(vals):
        return None, None
    return float(vals.mean()), float(vals.std())


def spartan_summary(records: dict) -> tuple[dict, dict]:
    """(results.json ``spartan`` section, ``spartan_runs``) from the stage results."""
    summary, runs = {}, {}
    for row in SPARTAN_ROWS:
        seeds = {s: r["metrics"] for s, r in records.get(row, {}).items()}
        if not seeds:
            continue
        name = ROW_NAMES[row]
        runs[name] = {str(s): {"metrics": m} for s, m in sorted(seeds.items())}
        summary[name] = {"seeds": sorted(seeds)}
        std = {}
        for key, src in SPARTAN_KEYS.items():
            summary[name][key], std[key] = _mean_std([m.get(src) for m in seeds.values()])
        summary[name]["std"] = std
    return summary, runs


def saras_summary(frame_rows: dict | None, edsk: dict | None) -> tuple[dict, dict]:
    """(results.json ``saras`` section: val-selected LOSO means, ``saras_runs``)."""
    summary, runs = {}, {}
    for part in (frame_rows, edsk):
        for name, row in ((part or {}).get("rows") or {}).items():
            runs[name] = row
            mean, std = row["val_selected"]["mean"], row["val_selected"]["std"]
            summary[name] = {k: mean[k] for k in SARAS_KEYS}
            summary[name]["accuracy"] = mean["accuracy"] / 100.0
            summary[name]["std"] = {k: std[k] for k in SARAS_KEYS}
            summary[name]["std"]["accuracy"] = std["accuracy"] / 100.0
            summary[name]["test_selected"] = {
                k: row["test_selected"]["mean"][k] / (100.0 if k == "accuracy" else 1.0)
                for k in SARAS_KEYS
            }
    return summary, runs


def tables(results: dict, spartan_md: str) -> str:
    """The papers' tables (markdown): SPARTAN Table 4, SARAS Tables I and II, closed loop."""
    lines = [f"# Results (`jspartan results --scale {results['scale']}`)", ""]
    c = results.get("commit", {})
    m = results.get("machine", {})
    lines += [
        f"commit {c.get('sha')}{' (with local changes)' if c.get('dirty') else ''}, "
        f"{m.get('cores')} x {m.get('cpu')} ({m.get('backend')}), {results.get('date')}, "
        f"total {sum(results.get('stages_s', {}).values()) / 60:.1f} min",
        "",
    ]
    if spartan_md:
        lines += ["## SPARTAN Table 4 (test split, mean ± std over seeds)", "", spartan_md]
        lines += _phase_output_table(results.get("spartan", {}))
    sar = results.get("saras", {})
    if sar:
        lines += [
            "## SARAS Table I (LOSO, validation-selected; mean ± std over folds)",
            "",
            "| Row | Accuracy | Edit | F1@10 | F1@25 | F1@50 |",
            "|---|---|---|---|---|---|",
        ]
        for name in SARAS_ROWS:
            if name in sar:
                r = sar[name]
                cells = [f"{r['accuracy']:.3f} ± {r['std']['accuracy']:.3f}"] + [
                    f"{r[k]:.1f} ± {r['std'][k]:.1f}" for k in SARAS_KEYS[1:]
                ]
                lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "results.json's `test_selected` is each fold's best test evaluation along training "
            "(selected on the test recording itself): optimistic, not a held-out figure.",
        ]
        look = [n for n in sar if n.startswith("EdSkResNet")]
        if len(look) > 1:
            lines += ["", "## SARAS Table II (look-ahead)", "", "| Row | Accuracy | Edit | F1@10 |"]
            lines.append("|---|---|---|---|")
            for name in look:
                r = sar[name]
                lines.append(
                    f"| {name} | {r['accuracy']:.3f} | {r['edit']:.1f} | {r['F1@10']:.1f} |"
                )
        lines.append("")
    loop = results.get("closed_loop", {})
    if loop:
        lines += [
            "## Closed loop (adversarial surgeon, same seeds per row)",
            "",
            "| Perception | Episodes | Success | Ticks below d_s (along the path) | Seconds "
            "below d_s | Excused: surgeon > v_bar / pinned | Min distance (mm) | Depth (mm) | "
            "Velocity violations | Completion median (s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name in PERCEPTIONS:
            if name in loop:
                r = loop[name]
                comp = r.get("completion_s_median")
                lines.append(
                    f"| {name} | {r['episodes']} | {r['success_rate']:.3f} | "
                    f"{r.get('below_d_s_ticks', r['distance_violations_raw'])} | "
                    f"{r.get('below_d_s_s', 0.0):.2f} | {r.get('excused_fast_ticks', 0)} / "
                    f"{r.get('excused_pinned_ticks', 0)} | {1e3 * r['min_distance_m']:.2f} | "
                    f"{1e3 * r.get('depth_m', 0.0):.2f} | {r['velocity_violations']} | "
                    f"{'n/a' if comp is None else f'{comp:.1f}'} |"
                )
        lines.append("")
    return "\n".join(lines) + "\n"


def _phase_output_table(spartan: dict) -> list[str]:
    """The online phase output of each row, raw and causally smoothed (markdown lines)."""
    cols = ("phase_accuracy", "phase_edit", "phase_F1@10")
    rows = [n for n in ROW_NAMES.values() if spartan.get(n, {}).get("phase_edit") is not None]
    if not rows:
        return []
    lines = [
        "## SPARTAN online phase output: raw and causally smoothed (HMM filter)",
        "",
        "| Row | Acc raw | Acc smoothed | Edit raw | Edit smoothed | F1@10 raw | F1@10 smoothed |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in rows:
        r = spartan[n]
        cells = []
        for c in cols:
            for key in (c, f"{c}_smoothed"):
                v = r.get(key)
                fmt = "{:.3f}" if c == "phase_accuracy" else "{:.1f}"  # a fraction; 0-100
                cells.append("n/a" if v is None else fmt.format(v))
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return lines + [""]


def _report(out, runner, records, scale_name, tasks) -> dict:
    import datetime
    import time

    t0 = time.time()
    from jspartan.files import atomic_write_bytes
    from training import results as TR

    results = {
        "scale": scale_name,
        "command": f"jspartan results --scale {scale_name} --out {out}",
        "commit": commit(),
        "machine": machine(),
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }
    spartan_md = ""
    plots_dir = os.path.join(out, "plots")
    os.makedirs(plots_dir, exist_ok=True)
    if "spartan" in tasks:
        results["spartan"], results["spartan_runs"] = spartan_summary(records["spartan"])
        if records.get("spartan_users"):
            results["spartan_users"] = records["spartan_users"]["metrics"]
        sdir = os.path.join(out, "spartan")
        runs = TR.collect(sdir)
        spartan_md = TR.markdown(TR.summarize(runs))
        for path in TR.plots(sdir, runs):
            shutil.copy(path, os.path.join(plots_dir, "spartan_" + os.path.basename(path)))
    if "saras" in tasks:
        results["saras"], results["saras_runs"] = saras_summary(
            records.get("saras_frame_rows"), records.get("saras_edsk")
        )
        edsk = (records.get("saras_edsk") or {}).get("workdir")
        for name in ("confusion.png", "ribbons.png"):
            if edsk and os.path.exists(os.path.join(edsk, name)):
                shutil.copy(os.path.join(edsk, name), os.path.join(plots_dir, f"saras_{name}"))
    if "closed_loop" in tasks:
        results["closed_loop"] = {p: records["closed_loop"][p] for p in records["closed_loop"]}
        for p in results["closed_loop"]:
            src = os.path.join(out, "closed_loop", p, "fig8.png")
            if os.path.exists(src):
                shutil.copy(src, os.path.join(plots_dir, f"closed_loop_{p}_fig8.png"))
    if (records.get("weights") or {}).get("spartan_test"):  # --scale ship
        results["ship"] = records["weights"]
    results["stages_s"] = runner.seconds()
    last = final_stage("report", tasks, SCALES[scale_name])
    results["stages_s"][last] = round(time.time() - t0, 2)  # up to writing this file
    md = tables(results, spartan_md)
    atomic_write_bytes(os.path.join(out, "tables.md"), md.encode())
    atomic_write_bytes(
        os.path.join(out, "results.json"), json.dumps(results, indent=1, sort_keys=True).encode()
    )
    return {"results": os.path.join(out, "results.json"), "tables": os.path.join(out, "tables.md")}


# ----------------------------------------------------------------------------- driver
def final_stage(name: str, tasks, scale: Scale) -> str:
    """``weights`` and ``report`` of a run of the scale's tasks; ``<name>-<tasks>`` of a subset.

    Subsets of the tasks can run at once into one --out (their other stages have distinct
    names); a run of every task afterwards then skips their finished stages and writes the
    weights and the report over all of them, since a subset's markers bear other names.
    """
    if set(tasks) == set(scale.tasks):
        return name
    return f"{name}-{'+'.join(t for t in TASKS if t in tasks)}"


def plan(scale: Scale, sp_cfg, tasks) -> dict[str, float]:
    """Stage names in run order with their predicted seconds (ETA)."""
    names = []
    if "spartan" in tasks:
        names += ["data_spartan"]
    if "saras" in tasks or "closed_loop" in tasks:
        names += ["data_saras"]
    if "spartan" in tasks:
        if int(sp_cfg.train.cache_draws) > 0:
            names += ["frame_cache"]
        names += [f"spartan_{r}_s0" for r in scale.spartan_rows]
        names += ["spartan_users_s0"] if scale.users_split else []
    if "saras" in tasks or "closed_loop" in tasks:
        names += ["saras_frame_rows"] if "saras" in tasks and not scale.ship else []
        names += ["saras_edsk"]
    if "closed_loop" in tasks:
        names += [f"closed_loop_{p}" for p in PERCEPTIONS]
    if "spartan" in tasks:
        names += [f"spartan_{r}_s{s}" for s in scale.extra_seeds for r in scale.spartan_rows]
    names += [final_stage(n, tasks, scale) for n in ("weights", "report")]
    pred = scale.predicted_s
    out = {}
    for n in names:
        row_s0 = n.rsplit("_s", 1)[0] + "_s0" if n.startswith("spartan_") else n.split("-")[0]
        out[n] = float(pred.get(n, pred.get(row_s0, 60.0)))
    return out


def _check_data(data: str) -> str:
    """An existing SPARTAN dataset given with --data (checked before anything is written)."""
    from jspartan.data import dataset as D

    m = D.open_dataset(data)
    if m.get("task") != "spartan":
        raise UserError(f"--data '{data}' is a {m.get('task')} dataset: pass a SPARTAN one")
    return os.path.abspath(data)


def run_all(
    scale_name: str, out: str, tasks=None, budget_min=None, log=None, quiet=False, data=None
):
    """Runs (or resumes) every stage of the scale; returns the results.json dict.

    ``tasks``: a subset of TASKS (default: the scale's).
    ``data``: an existing SPARTAN dataset to train on instead of generating one.
    """
    from training.stages import StageRunner, log_line

    log = log or log_line
    scale = SCALES[scale_name]
    tasks = scale.tasks if tasks is None else tuple(tasks)
    bad = [t for t in tasks if t not in TASKS]
    if bad or not tasks:
        raise UserError(f"unknown --tasks {bad or tasks}: use a comma-separated subset of {TASKS}")
    budget = scale.budget_min if budget_min is None else budget_min
    sp_cfg, sa_cfg = _configs(scale, out)
    given = _check_data(data) if data else None
    _claim(out, scale_name)
    runner = StageRunner(out, plan(scale, sp_cfg, tasks), log)
    inner = (lambda m: None) if quiet else log
    records: dict = {"spartan": {}, "closed_loop": {}}
    data = given or os.path.join(out, "spartan", "data")
    runs = os.path.join(out, "spartan", "runs")

    def spartan_row(row, seed):
        wd = os.path.join(runs, f"{row}_s{seed}")
        cfg = _spartan_cfg(sp_cfg, row, seed)
        return runner.run(f"spartan_{row}_s{seed}", lambda: _stage_spartan(cfg, wd, data))

    if "spartan" in tasks:
        runner.run("data_spartan", lambda: _stage_data_spartan(sp_cfg, out, given))
    if "saras" in tasks or "closed_loop" in tasks:
        runner.run("data_saras", lambda: _stage_data_saras(sa_cfg))
    if "spartan" in tasks:
        if int(sp_cfg.train.cache_draws) > 0:
            runner.run("frame_cache", lambda: _stage_frame_cache(sp_cfg, data))
        for row in scale.spartan_rows:
            records["spartan"].setdefault(row, {})[0] = spartan_row(row, 0)
        if scale.users_split:
            ucfg = _spartan_cfg(sp_cfg, "spartan", 0, split="users")
            uwd = os.path.join(out, "spartan", "users", "spartan_s0")
            records["spartan_users"] = runner.run(
                "spartan_users_s0", lambda: _stage_spartan(ucfg, uwd, data)
            )
    edsk_wd = os.path.join(out, "saras", "edsk")
    if "saras" in tasks and not scale.ship:
        records["saras_frame_rows"] = runner.run(
            "saras_frame_rows",
            lambda: _stage_saras(
                sa_cfg, os.path.join(out, "saras", "frame_rows"), SARAS_FRAME_ROWS, (0.0,), inner
            ),
        )
    if "saras" in tasks or "closed_loop" in tasks:
        records["saras_edsk"] = runner.run(
            "saras_edsk",
            lambda: _stage_saras(
                sa_cfg, edsk_wd, ("skResNet", "EdSkResNet"), (0.0,) + scale.lookahead_s, inner
            ),
        )
    if "closed_loop" in tasks:
        for p in PERCEPTIONS:
            dest = os.path.join(out, "closed_loop", p)
            records["closed_loop"][p] = runner.run(
                f"closed_loop_{p}",
                lambda p=p, dest=dest: _stage_closed_loop(scale, scale.saras, edsk_wd, p, dest),
            )
    if "spartan" in tasks:
        for seed in scale.extra_seeds:
            for row in scale.spartan_rows:
                name = f"spartan_{row}_s{seed}"
                need = runner.plan[name]
                s0 = runner.record(f"spartan_{row}_s0")
                need = s0["seconds"] if s0 else need
                reserve = sum(
                    runner.plan[final_stage(n, tasks, scale)] for n in ("weights", "report")
                )
                late = budget > 0 and runner.elapsed() + need + reserve > 60.0 * budget
                if late and runner.record(name) is None:
                    runner.skip(name, f"time budget {budget:g} min")
                    continue
                res = spartan_row(row, seed)
                if "skipped" not in res:
                    records["spartan"][row][seed] = res
    sp_wd = os.path.join(runs, "spartan_s0") if "spartan" in tasks else ""
    ed = edsk_wd if ("saras" in tasks or "closed_loop" in tasks) else ""
    records["weights"] = runner.run(
        final_stage("weights", tasks, scale),
        lambda: _stage_weights(sp_cfg, sa_cfg, out, sp_wd, ed, scale.ship, data),
    )
    runner.run(
        final_stage("report", tasks, scale),
        lambda: _report(out, runner, records, scale_name, tasks),
    )
    with open(os.path.join(out, "results.json")) as f:
        return json.load(f)


def run(args) -> int:
    if args.tasks is None:
        tasks = SCALES[args.scale].tasks
    else:
        tasks = tuple(t.strip() for t in args.tasks.split(",") if t.strip())
    res = run_all(args.scale, args.out, tasks, args.budget_min, quiet=args.quiet, data=args.data)
    print(
        f"results: {os.path.join(args.out, 'results.json')} ({sum(res['stages_s'].values()):.0f} s)"
    )
    return 0

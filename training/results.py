"""Results table and plots from finished workdirs: ``python -m training.results OUT``.

Reads ``OUT/runs/<row>_s<seed>/eval.json`` (written by ``jspartan train``),
writes ``OUT/results.json`` (per-run metrics and mean/std per row),
``OUT/table.md`` (a Table-4-style markdown table, mean +- std over seeds) and
plots under ``OUT/plots/``: per-episode phase ribbons (true vs predicted),
anticipation curves (true vs predicted time to each phase) and per-arm
triplet confusion (verb x target) of the seed-0 run of each row.
"""

from __future__ import annotations

import glob
import json
import os
import sys

import numpy as np

from sims import vocab

ROWS = (
    ("prior", "Phase prior (elapsed time)"),
    ("frame_only", "Frame-only network"),
    ("spartan", "Unified network (SPARTAN)"),
)
COLUMNS = (
    ("phase_accuracy", "Acc", 1),
    ("phase_precision", "Prec", 1),
    ("phase_recall", "Rec", 1),
    ("phase_jaccard", "Jacc", 1),
    ("ant_wMAE", "wMAE (min)", -1),
    ("ant_inMAE", "inMAE", -1),
    ("ant_oMAE", "oMAE", -1),
    ("mAP_v", "mAP_v", 1),
    ("mAP_t", "mAP_t", 1),
    ("mAP_vt", "mAP_vt", 1),
    ("mAP_ivt", "mAP_ivt", 1),
)


def collect(out: str) -> dict:
    runs = {}
    for path in sorted(glob.glob(os.path.join(out, "runs", "*", "eval.json"))):
        name = os.path.basename(os.path.dirname(path))
        row, _, seed = name.rpartition("_s")
        with open(path) as f:
            runs.setdefault(row, {})[int(seed)] = json.load(f)
    return runs


def summarize(runs: dict) -> dict:
    table = {}
    for row, seeds in runs.items():
        table[row] = {}
        for key, _, _ in COLUMNS:
            vals = np.array([r[key] for r in seeds.values() if r.get(key) is not None], float)
            table[row][key] = {
                "mean": float(vals.mean()) if len(vals) else None,
                "std": float(vals.std()) if len(vals) else None,
                "n": int(len(vals)),
            }
        table[row]["train_seconds"] = [r.get("train", {}).get("seconds") for r in seeds.values()]
    return table


def markdown(table: dict) -> str:
    head = "| Row | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]
    for row, label in ROWS:
        if row not in table:
            continue
        cells = []
        for key, _, _ in COLUMNS:
            s = table[row][key]
            cells.append("n/a" if s["mean"] is None else f"{s['mean']:.3f} ± {s['std']:.3f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def load_predictions(path: str) -> dict:
    """``predictions.npz`` of an evaluation as {episode: {kind: {name: array}}}."""
    eps = {}
    with np.load(path) as z:
        for k in z.files:
            ep, kind, name = k.split("_", 2)
            eps.setdefault(int(ep[2:]), {}).setdefault(kind, {})[name] = z[k]
    return eps


def plots(out: str, runs: dict) -> list[str]:
    import matplotlib  # heavy: matplotlib, only for plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: only for plots

    os.makedirs(os.path.join(out, "plots"), exist_ok=True)
    written = []
    for row, _ in ROWS:
        wd = os.path.join(out, "runs", f"{row}_s0")
        path = os.path.join(wd, "predictions.npz")
        if not os.path.exists(path):
            continue
        eps = load_predictions(path)
        ids = sorted(eps)
        fig, axes = plt.subplots(len(ids), 1, figsize=(10, 1.1 * len(ids) + 0.6), squeeze=False)
        for ax, i in zip(axes[:, 0], ids):
            pr = eps[i]["pred"]
            rows = [eps[i]["label"]["phase"], pr["phase_probs"].argmax(-1)]
            names = ["true", "pred"]
            if "phase_filtered" in pr:  # the causal phase filter's output
                rows.append(pr["phase_filtered"].argmax(-1))
                names = ["true", "raw", "smoothed"]
            ax.imshow(
                np.stack(rows),
                aspect="auto",
                cmap="tab10",
                vmin=0,
                vmax=9,
                interpolation="nearest",
            )
            ax.set_yticks(range(len(rows)), names)
            ax.set_xticks([])
            ax.set_title(f"episode {i}", fontsize=8, loc="left")
        axes[-1, 0].set_xlabel("time (s)")
        fig.suptitle(f"{row}: phase ribbons")
        fig.tight_layout()
        written.append(_save(fig, out, f"{row}_phase_ribbons.png"))
        e = eps[ids[0]]
        fig, axes = plt.subplots(2, 3, figsize=(11, 5), sharex=True, sharey=True)
        for c, ax in enumerate(axes.ravel()):
            ax.plot(e["label"]["ant"][:, c], "k-", label="true")
            ax.plot(e["pred"]["anticipation"][:, c], "r-", label="pred")
            ax.set_title(f"phase {c}", fontsize=9)
        axes[0, 0].legend(fontsize=8)
        fig.supxlabel("time (s)")
        fig.supylabel("time to phase (min)")
        fig.suptitle(f"{row}: anticipation, episode {ids[0]}")
        fig.tight_layout()
        written.append(_save(fig, out, f"{row}_anticipation.png"))
        # Per-arm action confusion: rows true <verb,target>, columns predicted.
        nt = vocab.NULL_TARGET + 1
        yt = np.concatenate([eps[i]["label"]["verb"] * nt + eps[i]["label"]["target"] for i in ids])
        pv = np.concatenate([eps[i]["pred"]["verb_probs"].argmax(-1) for i in ids])
        pt = np.concatenate([eps[i]["pred"]["target_probs"].argmax(-1) for i in ids])
        yp = pv * nt + pt
        classes = np.unique(yt)
        cm = np.zeros((len(classes), len(classes)))
        lut = {c: j for j, c in enumerate(classes)}
        for a, b in zip(yt.ravel(), yp.ravel()):
            if b in lut:
                cm[lut[a], lut[b]] += 1
        cm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
        names = [
            f"{(vocab.VERBS + ('idle',))[c // nt]}:{(vocab.TARGETS + ('-',))[c % nt]}"
            for c in classes
        ]
        fig, ax = plt.subplots(figsize=(0.3 * len(classes) + 3, 0.3 * len(classes) + 2.5))
        ax.imshow(cm, cmap="Blues", vmin=0, vmax=1)
        ax.set_xticks(range(len(classes)), names, rotation=90, fontsize=6)
        ax.set_yticks(range(len(classes)), names, fontsize=6)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(f"{row}: per-arm <verb, target> confusion (row-normalised)", fontsize=9)
        fig.tight_layout()
        written.append(_save(fig, out, f"{row}_triplet_confusion.png"))
    return written


def _save(fig, out: str, name: str) -> str:
    import matplotlib.pyplot as plt  # heavy: only for plots

    path = os.path.join(out, "plots", name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = argv[0]
    runs = collect(out)
    table = summarize(runs)
    md = markdown(table)
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(md)
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump({"runs": runs, "summary": table}, f, indent=1, sort_keys=True)
    written = plots(out, runs)
    print(md)
    print("\n".join(written))
    return 0


if __name__ == "__main__":
    sys.exit(main())

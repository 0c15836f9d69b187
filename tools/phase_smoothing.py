"""Causal smoothings of the online phase output, compared on stored predictions.

    python tools/phase_smoothing.py PREDICTIONS.npz --data DATASET [--train 0,1,3,...]

PREDICTIONS: ``jspartan eval --predictions FILE`` (per-frame ``phase_probs`` and labels of
the test episodes, 1 Hz); DATASET: the dataset whose training episodes calibrate the HMM
filter (their 1 Hz phase labels; default: every episode of DATASET that is not in
PREDICTIONS). Prints one markdown table: phase accuracy, edit, F1@10 and F1@50 of the raw
argmax and of each causal smoothing (every output at frame t uses frames <= t only), and
the mean delay (s) of the detected phase changes against the true ones.
"""

from __future__ import annotations

import argparse

import numpy as np

from jspartan import metrics as M
from jspartan.data import dataset as D
from jspartan.data.labels import label_stride
from jspartan.data.windows import label_frames
from jspartan.models.phase_filter import PhaseFilter, hysteresis, moving_average
from training.results import load_predictions


def train_labels(data, exclude, train=None):
    m = D.read_manifest(data)  # the listed episodes (a partial dataset will do)
    stride = label_stride(float(m["fps"]), float(m["label_hz"]))
    idx = train if train is not None else [e["index"] for e in m["episodes"]]
    out = []
    for i in idx:
        if i in exclude:
            continue
        ph = D.read_episode(data, i)["phase"]
        out.append(ph[label_frames(len(ph), stride)])
    return out


def change_delay(y, p):
    """Mean delay (s at 1 Hz) from each true phase start to the first frame at or after it
    where the output shows that phase (episodes' missing detections are skipped)."""
    delays = []
    for c in np.unique(y)[1:]:
        t0 = int(np.argmax(y == c))
        hit = np.nonzero(p[t0:] == c)[0]
        if len(hit):
            delays.append(int(hit[0]))
    return float(np.mean(delays)) if delays else float("nan")


def monotone(f: PhaseFilter) -> PhaseFilter:
    """The filter with every backward transition removed (phases only move forward)."""
    a = np.exp(f.log_trans)
    a = np.triu(a)
    a /= a.sum(1, keepdims=True)
    with np.errstate(divide="ignore"):
        return f.replace(log_trans=np.log(a))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("predictions")
    ap.add_argument("--data", required=True)
    ap.add_argument("--train", default=None, help="comma-separated training episodes")
    a = ap.parse_args(argv)
    eps = load_predictions(a.predictions)
    ids = sorted(eps)
    train = [int(x) for x in a.train.split(",")] if a.train else None
    # --train names the calibration episodes as given (the scored ones may be among them:
    # the selection on training episodes); without it, every unscored episode of --data.
    labels = train_labels(a.data, set() if train else set(ids), train)
    probs = [eps[i]["pred"]["phase_probs"] for i in ids]
    ys = [eps[i]["label"]["phase"] for i in ids]

    def hmm(**kw):
        f = PhaseFilter.fit(labels, 6, **kw)
        return lambda p: f.filter(p).argmax(-1)

    methods = {
        "raw argmax": lambda p: p.argmax(-1),
        "moving average 5 s": lambda p: moving_average(p, 5).argmax(-1),
        "moving average 15 s": lambda p: moving_average(p, 15).argmax(-1),
        "hysteresis 3 frames": lambda p: hysteresis(p.argmax(-1), 3),
        "hysteresis 8 frames": lambda p: hysteresis(p.argmax(-1), 8),
        "HMM, hybrid emission (p / prior), beta 1, pseudo 1": hmm(
            beta=1.0, pseudo=1.0, divide_prior=True
        ),
        "HMM, hybrid emission, beta 0.3, forward only": hmm(
            beta=0.3, pseudo=0.01, divide_prior=True, backward=False
        ),
        "HMM, emission p, beta 1": hmm(beta=1.0),
        "HMM, emission p, beta 0.3": hmm(beta=0.3),
        "**HMM, emission p, beta 0.1 (default)**": hmm(),
        "HMM, emission p, beta 0.1, forward only": hmm(backward=False),
        "HMM, emission p, beta 0.05": hmm(beta=0.05),
    }
    print(f"{len(ids)} test episodes {ids}, {sum(map(len, ys))} frames; filter fitted on "
          f"{len(labels)} episodes\n")  # fmt: skip
    print("| output | Acc | Edit | F1@10 | F1@50 | change delay (s) |")
    print("|---|---|---|---|---|---|")
    y = np.concatenate(ys)
    vid = np.concatenate([np.full(len(v), k) for k, v in enumerate(ys)])
    for name, fn in methods.items():
        preds = [fn(p) for p in probs]
        p = np.concatenate(preds)
        acc = M.phase_accuracy(y, p, vid, mode="video")
        seg = M.segmentation_scores(y, p, vid)
        delay = np.nanmean([change_delay(t, q) for t, q in zip(ys, preds)])
        print(
            f"| {name} | {acc:.3f} | {seg['edit']:.1f} | {seg['F1@10']:.1f} | "
            f"{seg['F1@50']:.1f} | {delay:.1f} |"
        )


if __name__ == "__main__":
    main()

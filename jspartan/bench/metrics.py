"""``jspartan bench metrics``: every metric over a SPARTAN-sized benchmark.

46 episodes of 6 minutes of synthetic labels and noisy predictions (phases,
per-arm <verb, target> actions, 78 triplets, anticipation at H = 2 min,
phase confidences), at 1 Hz (the SPARTAN annotation rate) and at a video
frame rate, timed on one CPU core (the process is pinned to one core and
BLAS pools are limited to one thread). Label synthesis is not timed.

Target: all metrics in under 2 s at 1 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

import jspartan.metrics as M

N_PHASES, N_ARMS, N_VERBS, N_TARGETS = 6, 2, 3, 13
HORIZON_MIN = 2.0
TARGET_S = 2.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="4 short episodes, 1 repeat (CI)")
    parser.add_argument("--episodes", type=int, default=46)
    parser.add_argument("--minutes", type=float, default=6.0, help="episode length")
    parser.add_argument("--fps", default="1,30", help="comma-separated frame rates")
    parser.add_argument("--repeats", type=int, default=3, help="best of N timings")
    parser.add_argument("--seed", type=int, default=0)


def _runs(rng, n: int, lo: int, hi: int) -> np.ndarray:
    """Start index of each run of a piecewise-constant sequence of length n."""
    lens = rng.integers(lo, hi + 1, size=n // lo + 2)
    starts = np.concatenate([[0], np.cumsum(lens)])
    return starts[starts < n]


def _piecewise(rng, n: int, lo: int, hi: int, values: np.ndarray) -> np.ndarray:
    starts = _runs(rng, n, lo, hi)
    seg = np.zeros(n, np.int64)
    seg[starts[1:]] = 1
    return values[: len(starts)][np.cumsum(seg)]


def _noisy(rng, y: np.ndarray, n_classes: int, fps: float, rate: float) -> np.ndarray:
    """Predictions = labels with short wrong bursts (about ``rate`` of frames)."""
    p = y.copy()
    burst = max(1, int(round(2 * fps)))
    n_bursts = int(rate * len(y) / burst) + 1
    for s in rng.integers(0, len(y), size=n_bursts):
        p[s : s + rng.integers(1, burst + 1)] = rng.integers(0, n_classes)
    return p


def make_episode(rng, fps: float, minutes: float) -> dict:
    """One synthetic episode: labels and matching noisy model outputs."""
    n = int(round(minutes * 60 * fps))
    f = fps
    order = np.concatenate([[0], rng.permutation(np.arange(1, N_PHASES))])
    phases = _piecewise(rng, n, int(20 * f), int(90 * f), np.resize(order, n))
    verbs = np.empty((n, N_ARMS), np.int64)
    targets = np.empty((n, N_ARMS), np.int64)
    for a in range(N_ARMS):
        # Actions last 2-6 s; about a third of the time the arm is idle (-1).
        k = n // max(1, int(2 * f)) + 2
        v = rng.integers(-1, N_VERBS, size=k)
        t = np.where(v < 0, -1, rng.integers(0, N_TARGETS, size=k))
        starts = _runs(rng, n, max(1, int(2 * f)), max(1, int(6 * f)))
        seg = np.zeros(n, np.int64)
        seg[starts[1:]] = 1
        idx = np.cumsum(seg)
        verbs[:, a], targets[:, a] = v[idx], t[idx]
    phase_pred = _noisy(rng, phases, N_PHASES, fps, 0.15)
    logits = rng.normal(size=(n, N_PHASES))
    logits[np.arange(n), phase_pred] += 2.5
    probs = np.exp(logits - logits.max(axis=1, keepdims=True))
    probs /= probs.sum(axis=1, keepdims=True)
    ant = M.anticipation_targets(phases, N_PHASES, HORIZON_MIN, fps)
    ant_pred = np.clip(ant + rng.normal(0, 0.3, ant.shape), 0, HORIZON_MIN)

    def onehot(ids, k):
        o = rng.random((n, N_ARMS, k)) * 0.5
        arm = np.arange(N_ARMS)[None]
        np.add.at(o, (np.arange(n)[:, None], arm, np.maximum(ids, 0)), (ids >= 0) * 1.0)
        return o / o.sum(axis=2, keepdims=True)

    return {
        "phases": phases,
        "phase_pred": phase_pred,
        "phase_probs": probs,
        "ant": ant,
        "ant_pred": ant_pred,
        "verbs": verbs,
        "targets": targets,
        "verb_scores": onehot(verbs, N_VERBS),
        "target_scores": onehot(targets, N_TARGETS),
        "left_action": np.where(verbs[:, 0] < 0, -1, verbs[:, 0] * N_TARGETS + targets[:, 0]),
        "right_action": np.where(verbs[:, 1] < 0, -1, verbs[:, 1] * N_TARGETS + targets[:, 1]),
    }


def make_benchmark(seed: int, n_episodes: int, fps: float, minutes: float) -> dict:
    rng = np.random.default_rng(seed)
    eps = [make_episode(rng, fps, minutes) for _ in range(n_episodes)]
    data = {k: np.concatenate([e[k] for e in eps]) for k in eps[0]}
    data["video_ids"] = np.repeat(np.arange(n_episodes), [len(e["phases"]) for e in eps])
    data["episodes"] = eps
    return data


def all_metrics(d: dict, fps: float) -> dict[str, float]:
    """Computes every metric once; returns seconds spent per group."""
    mapping = M.full_mapping(N_ARMS, N_VERBS, N_TARGETS)
    vid = d["video_ids"]
    sec = {}

    t0 = time.perf_counter()
    M.phase_metrics(d["phases"], d["phase_pred"], N_PHASES, vid, mode="video")
    M.phase_metrics(d["phases"], d["phase_pred"], N_PHASES, vid, mode="pooled")
    sec["phase"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    targets = [
        M.anticipation_targets(e["phases"], N_PHASES, HORIZON_MIN, fps) for e in d["episodes"]
    ]
    M.anticipation_mae(np.concatenate(targets), d["ant_pred"], HORIZON_MIN)
    sec["anticipation"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    labels = M.arm_labels_to_triplets(d["verbs"], d["targets"], mapping)
    scores = M.arm_scores_to_triplets(d["verb_scores"], d["target_scores"], mapping)
    for mode in ("video", "global"):
        M.triplet_summary(labels, scores, vid, mapping, mode)
    sec["triplet"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    for mode in ("pooled", "video"):
        M.segmentation_scores(d["phases"], d["phase_pred"], vid, mode=mode)
    sec["segmentation"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    eps = d["episodes"]
    M.complexity(
        [e["phases"] for e in eps],
        [e["left_action"] for e in eps],
        [e["right_action"] for e in eps],
        null_action=-1,
    )
    sec["complexity"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    M.expected_calibration_error(d["phase_probs"], d["phases"])
    M.reliability_bins(d["phase_probs"], d["phases"])
    sec["calibration"] = time.perf_counter() - t0
    return sec


def _one_core() -> str:
    """Pins this process to one core and BLAS/OpenMP pools to one thread."""
    note = "unpinned"
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        note = f"pinned to cpu {cpu}"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
    return note


def run(args) -> int:
    if args.quick:
        args.episodes, args.minutes, args.repeats = 4, 1.0, 1
    fps_list = [float(x) for x in str(args.fps).split(",") if x.strip()]
    pin = _one_core()
    results = []
    for fps in fps_list:
        d = make_benchmark(args.seed, args.episodes, fps, args.minutes)
        best = None
        for _ in range(max(1, args.repeats)):
            sec = all_metrics(d, fps)
            if best is None or sum(sec.values()) < sum(best.values()):
                best = sec
        total = sum(best.values())
        results.append(
            {
                "fps": fps,
                "frames": int(len(d["phases"])),
                "seconds": {k: round(v, 4) for k, v in best.items()},
                "total_s": round(total, 4),
                "target_s": TARGET_S if fps == 1 else None,
                "meets_target": bool(total < TARGET_S) if fps == 1 else None,
            }
        )
    out = {
        "bench": "metrics",
        "episodes": args.episodes,
        "minutes": args.minutes,
        "cpu": platform.processor() or platform.machine(),
        "threads": pin,
        "repeats": args.repeats,
        "results": results,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for r in results:
            parts = ", ".join(f"{k} {v:.3f}s" for k, v in r["seconds"].items())
            print(f"{r['fps']:g} Hz, {r['frames']} frames: total {r['total_s']:.3f}s ({parts})")
    return 0

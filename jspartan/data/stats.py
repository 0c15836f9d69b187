"""``jspartan stats DIR [--json]``: what a generated dataset contains."""

from __future__ import annotations

import json

import numpy as np

from jspartan import metrics
from jspartan.data import dataset as D
from jspartan.data import labels as LB
from jspartan.data import splits as SP
from jspartan.data.kinematics import kinematics_of
from jspartan.metrics.anticipation import anticipation_targets
from jspartan.models.prior import clock_scores
from sims import saras_layout, saras_task, vocab
from sims import saras_operator_modes as SOM
from sims.layout import WORKSPACE_HI, WORKSPACE_LO


def add_arguments(p):
    p.add_argument("dir", help="dataset directory (made by `jspartan generate`)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


# The clock baseline's settings (those of ``configs/spartan.py``: ``train.prior_bin_s``,
# ``model.horizon``) and how many disjoint test folds of the paper's size it is scored on.
CLOCK_BIN_S = 10.0
CLOCK_HORIZON_MIN = 2.0
CLOCK_FOLDS = 5


def _spread(x) -> dict:
    p10, p50, p90 = np.percentile(np.asarray(x, float), [10, 50, 90])
    return {
        "p10": float(p10),
        "p50": float(p50),
        "p90": float(p90),
        "p90_p10": float(p90 / p10) if p10 > 0 else None,
    }


def _finite(x):
    return float(x) if np.isfinite(x) else None


def clock_figures(labels: list, label_hz: float) -> dict:
    """How much elapsed time alone explains: the phase prior (:mod:`jspartan.models.prior`,
    10 s bins, H = 2 min) fitted on the train episodes and scored on the test episodes of
    the paper's split (``splits.episode_split``, seed 0: 41/5 of 46 episodes), and the mean
    over ``CLOCK_FOLDS`` disjoint test folds of the same size from the same permutation
    (fold 0 is the paper split). Empty when the dataset has fewer than 2 episodes."""
    n = len(labels)
    if n < 2:
        return {}
    paper = SP.episode_split(n, seed=0)
    n_test = len(paper["test"])
    perm = [int(i) for i in np.random.default_rng(0).permutation(n)]  # episode_split's
    assert sorted(perm[:n_test]) == paper["test"]
    folds = []
    for k in range(min(CLOCK_FOLDS, n // n_test)):
        test = sorted(perm[k * n_test : (k + 1) * n_test])
        train = [i for i in range(n) if i not in test]
        folds.append(
            clock_scores(
                [labels[i] for i in train],
                [labels[i] for i in test],
                label_hz,
                CLOCK_BIN_S,
                CLOCK_HORIZON_MIN,
            )
        )
    return {
        "split": f"paper ({n - n_test}/{n_test}, seed 0)",
        "bin_s": CLOCK_BIN_S,
        "horizon_min": CLOCK_HORIZON_MIN,
        "phase_accuracy": _finite(folds[0]["phase_accuracy"]),
        "wMAE_min": _finite(folds[0]["wMAE"]),
        "folds": len(folds),
        "phase_accuracy_folds_mean": _finite(np.nanmean([f["phase_accuracy"] for f in folds])),
        "wMAE_min_folds_mean": _finite(np.nanmean([f["wMAE"] for f in folds])),
    }


# The kinematics-only probe: a KNN_K-nearest-neighbour vote on the current frame's eight
# kinematic numbers (per arm x, y, z, jaw opening as the sensors read them, normalised as the
# networks see them), each recording classified from the others (leave one out).
KNN_K = 7


def knn_probe(kins: list, labels: list, k: int = KNN_K) -> dict:
    """Leave-one-recording-out ``k``-NN frame accuracy (%) of ``labels`` from ``kins``
    (per recording (T, D) and (T,)); None with fewer than 2 recordings."""
    if len(kins) < 2:
        return {"k": k, "accuracy": None}
    right = total = 0
    for i in range(len(kins)):
        train = np.concatenate([x for j, x in enumerate(kins) if j != i])
        lab = np.concatenate([y for j, y in enumerate(labels) if j != i])
        d = ((kins[i][:, None, :] - train[None]) ** 2).sum(-1)
        near = np.argpartition(d, min(k, len(train) - 1) - 1, axis=1)[:, :k]
        votes = np.apply_along_axis(np.bincount, 1, lab[near], minlength=int(lab.max()) + 1)
        right += int(np.sum(votes.argmax(1) == labels[i]))
        total += len(labels[i])
    return {"k": k, "accuracy": 100.0 * right / total}


def saras_stats(root: str, manifest: dict) -> dict:
    """What ``jspartan stats`` prints for a SARAS dataset."""
    fps_ = float(manifest["fps"])
    durs, per_action = [], {a: [] for a in SOM.ACTIONS}
    colours, orients, users = [0, 0, 0], [0] * saras_layout.N_ORIENT, set()
    in_order = phases_in_order = complete = 0
    kins, labels = [], []
    for e in manifest["episodes"]:
        ep = D.read_episode(root, e["index"])
        act = ep["action"].astype(np.int32)
        kins.append(kinematics_of(ep))
        labels.append(act)
        durs.append(len(act) / fps_)
        labs, lens = saras_task.runs(act)
        in_order += list(labs) == list(range(SOM.N_ACTIONS))
        for lab, n in zip(labs, lens):
            per_action[SOM.ACTIONS[lab]].append(n / fps_)
        phases_in_order += list(saras_task.runs(ep["phase"])[0]) == [0, 1, 2]
        colours[int(saras_task.scalar(ep["colour"]))] += 1
        orients[int(saras_task.scalar(ep["orient"]))] += 1
        users.add(int(saras_task.scalar(ep["user"])))
        complete += bool(saras_task.scalar(ep["complete"]))
    summ = lambda v: {"mean": float(np.mean(v)), "std": float(np.std(v))} if v else None
    return {
        "task": "saras",
        "episodes": len(manifest["episodes"]),
        "users": len(users),
        "frames": int(sum(e["frames"] for e in manifest["episodes"])),
        "fps": fps_,
        "duration_s": summ(durs),
        "per_colour": dict(zip(saras_layout.COLOURS, colours)),
        "per_orientation": orients,
        "actions_in_order": int(in_order),
        "phases_in_order": int(phases_in_order),
        "complete": int(complete),
        "action_duration_s": {k: summ(v) for k, v in per_action.items()},
        "kinematics_knn": knn_probe(kins, labels),
    }


def dataset_stats(root: str) -> dict:
    m = D.open_dataset(root)
    if m["task"] != "spartan":
        return saras_stats(root, m)
    fps, label_hz = float(m["fps"]), float(m["label_hz"])
    phases, lefts, rights = [], [], []
    durations, phase_dur = [], {k: [] for k in range(vocab.N_PHASES)}
    in_order, trip_set, trip_durs = [], set(), []
    users = set()
    clock_labels = []
    max_speed, lost, below = 0.0, 0, float("inf")
    for e in m["episodes"]:
        ep = D.read_episode(root, e["index"])
        # Physics health: ring speeds from stored poses, rings that left the reachable
        # workspace (exploded or tunnelled away) and the lowest ring height (tunnelling).
        rp = ep["ring_pos"].astype(np.float64)
        if len(rp) > 1:
            max_speed = max(
                max_speed, float(np.max(np.linalg.norm(np.diff(rp, axis=0), axis=-1)) * fps)
            )
        lo, hi = np.asarray(WORKSPACE_LO) - 0.01, np.asarray(WORKSPACE_HI) + 0.01
        lost += int(np.sum(np.any((rp[-1, :, :2] < lo[:2]) | (rp[-1, :, :2] > hi[:2]), axis=-1)))
        below = min(below, float(rp[..., 2].min()))
        users.add(int(ep["user"]))
        ph = ep["phase"].astype(np.int32)
        durations.append(len(ph) / fps)
        for k in range(vocab.N_PHASES):
            phase_dur[k].append(np.sum(ph == k) / fps)
        visited = [int(s[0]) for s in LB.segments(ph)]
        in_order.append(visited == list(range(vocab.N_PHASES)))
        tid = LB.triplet_ids(ep["verb"], ep["target"])
        for arm in range(2):
            for lab, _, n in LB.segments(tid[:, arm]):
                if lab >= 0:
                    trip_set.add(int(lab))
                    trip_durs.append(n / fps)
        lab = LB.sample_labels(ep, fps, label_hz)
        lab["phase"] = lab["phase"].astype(np.int32)
        lab["ant"] = anticipation_targets(lab["phase"], vocab.N_PHASES, CLOCK_HORIZON_MIN, label_hz)
        clock_labels.append({k: lab[k] for k in ("phase", "ant", "verb", "target")})
        phases.append(lab["phase"])
        lefts.append(LB.arm_action_ids(lab["verb"][:, 0], lab["target"][:, 0]))
        rights.append(LB.arm_action_ids(lab["verb"][:, 1], lab["target"][:, 1]))
    cx = metrics.complexity(phases, lefts, rights, null_action=LB.NULL_ACTION)
    td = np.asarray(trip_durs) if trip_durs else np.zeros(1)
    return {
        "task": "spartan",
        "episodes": len(m["episodes"]),
        "users": len(users),
        "frames": int(sum(e["frames"] for e in m["episodes"])),
        "fps": fps,
        "label_hz": label_hz,
        "duration_s_mean": float(np.mean(durations)),
        "phase_durations_s": {str(k): float(np.mean(v)) for k, v in phase_dur.items()},
        "duration_s_spread": _spread(durations),
        "phase_durations_s_spread": {str(k): _spread(v) for k, v in phase_dur.items()},
        # Each phase's share of its episode, spread over episodes: a clock can read the phase
        # off the elapsed time only when these shares hardly vary.
        "phase_share_spread": {
            str(k): _spread(np.asarray(v) / np.asarray(durations)) for k, v in phase_dur.items()
        },
        "clock_baseline": clock_figures(clock_labels, label_hz),
        "phases_in_order": bool(all(in_order)),
        "episodes_complete": int(sum(in_order)),
        "distinct_triplets": len(trip_set),
        # The vocabulary's triplets (an arm never targets itself, only rings are grasped)
        # that no episode shows, by name.
        "triplets_possible": len(vocab.TRIPLETS),
        "triplets_unseen": [
            vocab.triplet_name(k) for k in range(len(vocab.TRIPLETS)) if k not in trip_set
        ],
        "triplet_duration_s_p5": float(np.percentile(td, 5)),
        "triplet_duration_s_p95": float(np.percentile(td, 95)),
        "triplet_duration_s_median": float(np.median(td)),
        "max_ring_speed_m_s": max_speed,
        "rings_lost": lost,
        "min_ring_z_m": below,
        "complexity": {
            k: (float(v) if isinstance(v, (int, float, np.floating, np.integer)) else v)
            for k, v in cx.items()
        },
    }


def run(args):
    s = dataset_stats(args.dir)
    if args.json:
        print(json.dumps(s))
    else:
        for k, v in s.items():
            print(f"{k:>24}: {v}")
    return 0

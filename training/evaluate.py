"""``jspartan eval``: every SPARTAN metric of a trained workdir on a test split.

Evaluation runs at the annotation rate (1 Hz, frames 0, s, 2s, ... of each
stored episode) with the nominal camera (no augmentation). Every frame is
rendered and embedded once; the window ending at each frame (padding rule of
:mod:`jspartan.models.inputs`) goes through the temporal branches, so the
prediction at frame t uses frames <= t only, exactly as the streaming
predictor would. Metrics (all through :mod:`jspartan.metrics`):

* phase: accuracy (video mean and pooled), precision, recall, Jaccard, and
  the segmentation row (edit, F1@10/25/50); with a phase filter
  (:class:`jspartan.models.phase_filter.PhaseFilter`, fitted on the training split's
  labels) the same of the causally smoothed output as ``phase_<metric>_smoothed``;
* anticipation (horizon ``model.horizon`` minutes, targets from the 1 Hz
  labels): inMAE, oMAE, wMAE, eMAE, pMAE, dMAE, mMAE, MAE;
* triplets: mAP_i, mAP_v, mAP_t, mAP_iv, mAP_it, mAP_ivt, mAP_vt, video-wise
  (ivtmetrics' default) and global (``*_global``). The triplet set is every
  <arm, verb, target> combination (78); classes never positive are NaN and
  dropped as ivtmetrics does, so this equals scoring the observed set.
"""

from __future__ import annotations

import json
import math
import os

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax

from common.errors import UserError
from jspartan import files, weights
from jspartan import metrics as M
from jspartan.data import dataset as D
from jspartan.data import splits as S
from jspartan.data import windows as W
from jspartan.data.labels import label_stride
from jspartan.models.phase_filter import PhaseFilter
from jspartan.models.prior import PhasePrior
from jspartan.options import add_overwrite
from sims import vocab
from training import checkpoint as ckpt
from training import pipeline as PL
from training.train_state import init_state

N_ARMS = 2


def add_arguments(p) -> None:
    p.add_argument(
        "--workdir",
        default=None,
        help="a `jspartan train` workdir (default: the shipped unified network)",
    )
    p.add_argument(
        "--data",
        default=None,
        help="dataset directory (default: the one trained on; without --workdir: the shipped "
        "evaluation set, held-out default episodes)",
    )
    p.add_argument("--split", default=None, choices=S.KINDS, help="test split (default: config's)")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument("--predictions", default=None, help="also write per-frame predictions (npz)")
    add_overwrite(p, "--predictions file")


def label_episode(ep: dict, stride: int, n_phases: int, horizon: float, label_hz: float) -> dict:
    """The 1 Hz labels of a stored (10 Hz) episode, anticipation targets built at 1 Hz."""
    idx = W.label_frames(len(ep["phase"]), stride)
    out = {k: ep[k][idx] for k in ("phase", "verb", "target")}
    out["ant"] = M.anticipation_targets(out["phase"], n_phases, horizon, label_hz)
    out["frames"] = idx
    return out


def _softmax(x):
    return np.asarray(jax.nn.softmax(jnp.asarray(x, jnp.float32), axis=-1))


def make_predictor(cfg, model, batch: int):
    """Returns ``predict(variables, ep, frames) -> dict`` of per-frame probabilities."""
    h, w = cfg.model.image_size
    t = cfg.model.long_len

    @jax.jit
    def embed(variables, states):
        images = PL.render_chunk(
            states, jax.random.PRNGKey(0), h, w, False, None, cfg.train.renderer
        )
        return model.apply(variables, images, False, method=model.embed)

    @jax.jit
    def heads(variables, win):
        return model.apply(variables, win, False, method=model.temporal)

    def predict(variables, ep, frames):
        n = len(frames)
        pad = math.ceil(n / batch) * batch
        idx = np.concatenate([frames, np.full(pad - n, frames[-1])])
        emb = []
        for s in range(0, pad, batch):
            states = {k: jnp.asarray(ep[k][idx[s : s + batch]]) for k in W.STATE_FIELDS}
            emb.append(embed(variables, states))
        emb = jnp.concatenate(emb)[:n]
        widx = W.episode_window_index(n, t)
        widx = np.concatenate([widx, np.repeat(widx[-1:], pad - n, 0)])
        outs = [heads(variables, emb[widx[s : s + batch]]) for s in range(0, pad, batch)]
        out = {k: np.concatenate([np.asarray(o[k]) for o in outs])[:n] for k in outs[0]}
        stack = lambda kind: np.stack([out[f"{kind}_left"], out[f"{kind}_right"]], axis=1)
        return {
            "phase_probs": _softmax(out["phase"]),
            "anticipation": out["anticipation"].astype(np.float64),
            "verb_probs": _softmax(stack("verb")),
            "target_probs": _softmax(stack("target")),
        }

    return predict


SMOOTHED_KEYS = ("accuracy", "jaccard", "edit", "F1@10", "F1@25", "F1@50")


def _phase_scores(y, p, vid, n_phases, suffix=""):
    out = {}
    ph = M.phase_metrics(y, p, n_phases, vid, mode="video")
    out.update({f"phase_{k}{suffix}": v for k, v in ph.items()})
    seg = M.segmentation_scores(y, p, vid)
    out.update({f"phase_{k}{suffix}": v for k, v in seg.items() if k != "accuracy"})
    return out


def compute_metrics(
    labels: list, preds: list, n_phases: int, horizon: float, phase_filter=None
) -> dict:
    """All SPARTAN metrics from per-episode label and prediction dicts (1 Hz frames).

    ``phase_filter``: a :class:`PhaseFilter`; adds ``phase_filtered`` (its causal posterior)
    to each prediction dict and the ``phase_<k>_smoothed`` metrics (k in SMOOTHED_KEYS).
    """
    cat = lambda xs, k: np.concatenate([x[k] for x in xs])
    vid = np.concatenate([np.full(len(x["phase"]), i) for i, x in enumerate(labels)])
    y, p = cat(labels, "phase"), np.argmax(cat(preds, "phase_probs"), -1)
    out = _phase_scores(y, p, vid, n_phases)
    out["phase_accuracy_pooled"] = M.phase_accuracy(y, p, vid, mode="pooled")
    if phase_filter is not None:
        for pr in preds:
            pr["phase_filtered"] = phase_filter.filter(pr["phase_probs"])
        ps = np.argmax(cat(preds, "phase_filtered"), -1)
        sm = _phase_scores(y, ps, vid, n_phases, "_smoothed")
        out.update({f"phase_{k}_smoothed": sm[f"phase_{k}_smoothed"] for k in SMOOTHED_KEYS})
    ant = M.anticipation_mae(cat(labels, "ant"), cat(preds, "anticipation"), horizon)
    out.update({f"ant_{k}": v for k, v in ant.items() if k != "per_phase"})
    out["ant_per_phase"] = ant["per_phase"]
    mapping = M.full_mapping(N_ARMS, vocab.NULL_VERB, vocab.NULL_TARGET)
    tl = M.arm_labels_to_triplets(
        cat(labels, "verb"), cat(labels, "target"), mapping, vocab.NULL_VERB, vocab.NULL_TARGET
    )
    vp, tp = cat(preds, "verb_probs"), cat(preds, "target_probs")
    ts = M.arm_scores_to_triplets(vp[..., : vocab.NULL_VERB], tp[..., : vocab.NULL_TARGET], mapping)
    out.update(M.triplet_summary(tl, ts, vid, mapping, "video"))
    out.update(
        {f"{k}_global": v for k, v in M.triplet_summary(tl, ts, vid, mapping, "global").items()}
    )
    out["test_episodes"] = len(labels)
    out["test_frames"] = len(y)
    return _jsonable(out)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (np.ndarray, list, tuple)):
        return [_jsonable(v) for v in np.asarray(x).tolist()]
    if isinstance(x, (float, np.floating)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def _episodes(cfg, data, manifest, indices):
    fps, label_hz = float(manifest["fps"]), float(manifest["label_hz"])
    eps = W.load_episodes(data, indices, cfg.model.num_phases, cfg.model.horizon, fps)
    stride = label_stride(fps, label_hz)
    labels = [
        label_episode(e, stride, cfg.model.num_phases, cfg.model.horizon, label_hz) for e in eps
    ]
    return eps, labels, label_hz


def fit_phase_filter(cfg, data: str, manifest: dict, train: list[int]) -> PhaseFilter:
    """The phase filter calibrated on the 1 Hz phase labels of episodes ``train``."""
    stride = label_stride(float(manifest["fps"]), float(manifest["label_hz"]))
    seqs = []
    for i in train:
        ph = D.read_episode(data, int(i))["phase"]
        seqs.append(ph[W.label_frames(len(ph), stride)])
    return PhaseFilter.fit(seqs, cfg.model.num_phases)


def evaluate_episodes(cfg, model, variables, eps: list, labels: list, phase_filter=None) -> dict:
    """Metrics of a network on loaded episodes and their 1 Hz labels (:func:`label_episode`)."""
    predict = make_predictor(cfg, model, int(cfg.train.eval_batch))
    preds = [predict(variables, e, lab["frames"]) for e, lab in zip(eps, labels)]
    result = compute_metrics(labels, preds, cfg.model.num_phases, cfg.model.horizon, phase_filter)
    if phase_filter is not None:
        result["phase_filter"] = phase_filter.to_dict()
    result["predictions"] = {
        "episodes": [int(e["index"]) for e in eps],
        "labels": labels,
        "preds": preds,
    }
    return result


def evaluate_model(
    cfg, model, variables, data: str, test: list[int], train: list[int] | None = None
) -> dict:
    """Metrics of a network on episodes ``test``; ``predictions`` holds the raw outputs.
    ``train``: the training episodes, to calibrate the phase filter (smoothed metrics)."""
    manifest = D.open_dataset(data)
    eps, labels, _ = _episodes(cfg, data, manifest, test)
    pf = fit_phase_filter(cfg, data, manifest, train) if train else None
    return evaluate_episodes(cfg, model, variables, eps, labels, pf)


def evaluate_prior(cfg, data: str, manifest: dict, split: dict | None = None) -> dict:
    """Fits the elapsed-time phase prior on the train split and scores the test split."""
    tc, mc = cfg.train, cfg.model
    split = split or S.make_split(manifest, tc.split, tc.split_seed, n_users_out=tc.n_users_out)
    _, train_labels, label_hz = _episodes(cfg, data, manifest, split["train"])
    _, labels, _ = _episodes(cfg, data, manifest, split["test"])
    prior = PhasePrior.fit(
        train_labels, label_hz, tc.prior_bin_s, mc.num_phases, mc.num_verbs, mc.num_targets
    )
    preds = [prior.predict(len(lab["phase"]), label_hz) for lab in labels]
    pf = PhaseFilter.fit([lab["phase"] for lab in train_labels], mc.num_phases)
    result = compute_metrics(labels, preds, mc.num_phases, mc.horizon, pf)
    result["predictions"] = {"episodes": split["test"], "labels": labels, "preds": preds}
    return result


def save_predictions(path: str, pred: dict) -> None:
    """Per-episode labels and predictions as ``ep{i}_{name}`` arrays of one npz."""
    arrays = {}
    for i, lab, pr in zip(pred["episodes"], pred["labels"], pred["preds"]):
        arrays.update({f"ep{i}_label_{k}": v for k, v in lab.items()})
        arrays.update({f"ep{i}_pred_{k}": v for k, v in pr.items()})
    with files.atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def evaluate_workdir(workdir: str, data: str | None = None, split: str | None = None) -> dict:
    """Loads the last checkpoint of ``workdir`` and evaluates it (the ``jspartan eval`` body)."""
    rec = ckpt.read_workdir(workdir)
    cfg = ml_collections.ConfigDict(rec["config"])
    if cfg.model.name != "prior" and not ckpt.has_checkpoint(workdir):
        raise UserError(f"workdir '{workdir}' has no checkpoint yet: run `jspartan train` on it")
    data = data or rec["data"]
    manifest = D.open_dataset(data)
    tc = cfg.train
    sp = S.make_split(manifest, split or tc.split, tc.split_seed, n_users_out=tc.n_users_out)
    if cfg.model.name == "prior":
        result = evaluate_prior(cfg, data, manifest, sp)
    else:
        model = PL.build_model(cfg)

        # Only the state's structure matters here: a schedule gives the trained layout.
        tx = optax.adamw(lambda step: 1e-4, weight_decay=tc.weight_decay)
        template = init_state(model, cfg, jax.random.PRNGKey(0), tx)
        mgr = ckpt.manager(workdir, tc.checkpoint_every, tc.keep_checkpoints)
        state = ckpt.restore(mgr, template)
        if state is None:
            raise UserError(
                f"workdir '{workdir}' has no checkpoint yet: run `jspartan train` on it"
            )
        variables = {"params": state.params, "batch_stats": state.batch_stats}
        result = evaluate_model(cfg, model, variables, data, sp["test"], sp["train"])
        result["step"] = int(state.step)
    result["split"] = split or tc.split
    result["data"] = os.path.abspath(data)
    result["same_dataset_as_training"] = ckpt.dataset_fingerprint(manifest) == rec["dataset"]
    return result


def _shipped_network():
    w = weights.load_shipped("spartan", "pass --workdir of a `jspartan train` run")
    variables = jax.tree_util.tree_map(jnp.asarray, w.variables)
    pf = w.info.get("phase_filter")
    return w.config, PL.build_model(w.config), variables, PhaseFilter.from_dict(pf) if pf else None


def evaluate_shipped(data: str | None, split: str | None = None) -> dict:
    """The shipped unified network (:mod:`jspartan.weights`) on the test split of ``data``,
    or, with ``data=None``, on the shipped evaluation set (:func:`evaluate_eval_set`)."""
    if data is None:
        if split is not None:
            raise UserError("--split needs --data: the shipped evaluation set has no split")
        return evaluate_eval_set(weights.shipped_eval_path())
    cfg, model, variables, pf = _shipped_network()
    manifest = D.open_dataset(data)
    tc = cfg.train
    sp = S.make_split(manifest, split or tc.split, tc.split_seed, n_users_out=tc.n_users_out)
    eps, labels, _ = _episodes(cfg, data, manifest, sp["test"])
    pf = pf or fit_phase_filter(cfg, data, manifest, sp["train"])
    result = evaluate_episodes(cfg, model, variables, eps, labels, pf)
    result["split"] = split or tc.split
    result["data"] = os.path.abspath(data)
    result["weights"] = weights.shipped_path("spartan")
    return result


def evaluate_eval_set(path: str) -> dict:
    """The shipped unified network on an evaluation set file (:mod:`jspartan.data.evalset`:
    1 Hz states and labels of held-out episodes), rendered here with the nominal camera."""
    from jspartan.data import evalset

    cfg, model, variables, pf = _shipped_network()
    es = evalset.read(path)
    if pf is None:
        raise UserError(
            f"the shipped weights hold no phase filter for '{path}': pass --data of a dataset "
            "to calibrate one on its training split"
        )
    label_hz = float(es["meta"]["label_hz"])
    labels = [
        label_episode(e, 1, cfg.model.num_phases, cfg.model.horizon, label_hz)
        for e in es["episodes"]
    ]
    result = evaluate_episodes(cfg, model, variables, es["episodes"], labels, pf)
    result["eval_set"] = {k: es["meta"][k] for k in ("source", "episodes", "users")}
    result["data"] = os.path.abspath(path)
    result["weights"] = weights.shipped_path("spartan")
    return result


def run(args) -> int:
    if args.predictions is not None:
        files.check_output_file(args.predictions, "--predictions", args.overwrite)
    if args.workdir is None:
        result = evaluate_shipped(args.data, args.split)
    else:
        result = evaluate_workdir(args.workdir, args.data, args.split)
    pred = result.pop("predictions")
    if args.predictions:
        save_predictions(args.predictions, pred)
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        keys = (
            "phase_accuracy",
            "phase_jaccard",
            "phase_edit",
            "phase_F1@10",
            "phase_accuracy_smoothed",
            "phase_edit_smoothed",
            "phase_F1@10_smoothed",
            "ant_wMAE",
            "ant_inMAE",
            "ant_oMAE",
            "mAP_v",
            "mAP_t",
            "mAP_vt",
            "mAP_ivt",
        )
        for k in keys:
            print(f"{k:>16s}  {result.get(k)}")
    return 0

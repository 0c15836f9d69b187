"""EdSkResNet action segmentation on the SARAS recordings: LOSO training and evaluation.

``results = train_and_evaluate(cfg, workdir)`` (``jspartan train --config
configs/saras.py:<variant>``) does what section VI-A/B of the SARAS paper
describes, on simulated recordings:

* **Data**: the config's dataset (generated into ``WORKDIR/data`` when
  ``train.dataset`` is empty), frames rendered once per recording under its
  own randomised light and camera (:func:`sims.saras_task.render_episode`),
  the motion history image of each frame over ``model.mhi_window`` steps and
  the kinematic window of both arms (x, y, z, gripper opening; fixed affine
  normalisation) over ``model.kin_window`` steps, with the padding rule of
  :mod:`jspartan.models.inputs`.
* **Leave one sample out**: fold f tests on recording f. Every fold trains
  its own network; the folds are ``jax.vmap``-ed into one program (one
  compile, one large batch on the accelerator).
* **Training**: Adam, categorical cross-entropy. The per-frame networks
  (kClass, ResNet, sResNet, skResNet) are trained on single steps. EdSkResNet
  is trained in two stages, as the paper allows ("pre-train the
  Spatial-Kinematic network"): stage 1 is the skResNet; stage 2 trains the
  temporal stage on the frozen stage-1 features over windows of ``model.seq_len``
  steps (loss over the window's real steps, weighted toward the newest ones, eq. 1);
  in the residual design the frame classifier stays stage 1's and the TCN learns
  a correction of its logits (:func:`train_tcn`).
  Both stages are exactly the model's ``frame_features`` and ``temporal``,
  so the kept variables are a complete :class:`jspartan.models.EdSkResNet`
  (its streaming predictor gives the same outputs as the evaluation here).
* **Checkpoint selection** every ``eval_every`` steps, preferring edit-score
  gains over accuracy gains (lexicographic: a higher edit wins; at equal edit
  a higher accuracy), on ``train.select_on``: ``"val"`` (default: one
  training recording, the next index, is held out of the fold's training
  set) or ``"test"`` (the paper's protocol, which selects on the test
  recording itself). With ``reload_best`` a worse evaluation reloads the best
  weights (and optimiser state), "for the following iterations". Scores of
  both selections are reported (test-selected ones track the best test
  evaluation seen along the val-driven run).
* **Look-ahead** (Table II): the TCN is trained and scored against labels
  shifted ``s`` seconds into the future (``y[min(t + s * fps, T - 1)]``).
* **Median model**: per row the fold whose test accuracy is the median is
  kept (``WORKDIR/models/<row>.msgpack``) and its scores are reported beside
  the mean and std over folds.

Outputs in ``WORKDIR``: ``results.json``, ``confusion.png`` (EdSkResNet),
``ribbons.png`` (Fig. 6-style), ``models/``.
"""

from __future__ import annotations

import json
import os
import time

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from common.errors import UserError
from jspartan import metrics
from jspartan.models import EdSkResNet
from jspartan.streaming import SarasStreamer
from training.saras_data import eval_table as _eval_table
from training.saras_data import folds as _folds
from training.saras_data import index_table as _index_table
from training.saras_data import load_recordings, shifted
from training.saras_data import stack_recordings as _stack
from training.saras_plots import confusion
from training.saras_plots import plots as _plots

FRAME_VARIANTS = ("kClass", "ResNet", "sResNet", "skResNet")


# ----------------------------------------------------------------------------- selection
def _score(y, p):
    s = metrics.segmentation_scores([y], [p], mode="video")
    return s


SELECT_BY = ("edit", "accuracy")


def _better(new, best, by="edit"):
    """``by="edit"``: edit-score gains first, then accuracy gains (the paper's validation
    strategy); ``"accuracy"``: accuracy first, then edit."""
    keys = ("edit", "accuracy") if by == "edit" else ("accuracy", "edit")
    return tuple(new[k] for k in keys) > tuple(best[k] for k in keys)


def class_weights(labels, n_classes: int, mode: str) -> jnp.ndarray:
    """Per-class loss weights (n_classes,) from training ``labels``: ``"none"`` ones;
    ``"sqrt_inv"`` 1/sqrt(frequency), scaled to mean 1 over the frames."""
    if mode == "none":
        return jnp.ones(n_classes)
    if mode != "sqrt_inv":
        raise UserError(f"train.class_weight must be 'none' or 'sqrt_inv', got {mode!r}")
    freq = np.bincount(np.asarray(labels), minlength=n_classes).astype(np.float64) + 1.0
    w = 1.0 / np.sqrt(freq / freq.sum())
    w = w / np.sum(w * freq / freq.sum())
    return jnp.asarray(w, jnp.float32)


def _where(mask, a, b):
    """Per-fold select on trees with a leading fold axis."""
    return jax.tree_util.tree_map(
        lambda x, y: jnp.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b
    )


class _Selector:
    """Tracks per-fold best checkpoints under both selection protocols."""

    def __init__(self, folds, data, truths, by="edit"):
        if by not in SELECT_BY:
            raise UserError(f"train.select_by must be one of {SELECT_BY}, got {by!r}")
        self.folds, self.data, self.truths, self.by = folds, data, truths, by
        self.best_sel = [{"edit": -1.0, "accuracy": -1.0}] * len(folds)
        self.best_test = [{"edit": -1.0, "accuracy": -1.0}] * len(folds)
        self.pred_sel = [None] * len(folds)
        self.pred_test = [None] * len(folds)

    def update(self, preds):
        """preds: (F, 2, Tmax) predictions on [test, selection]; returns improved (F,) bool."""
        improved = np.zeros(len(self.folds), bool)
        for f, (te, va, _) in enumerate(self.folds):
            pt = preds[f, 0, : self.data["lens"][te]]
            pv = preds[f, 1, : self.data["lens"][va]]
            st, sv = _score(self.truths[te], pt), _score(self.truths[va], pv)
            if _better(sv, self.best_sel[f], self.by):
                self.best_sel[f], self.pred_sel[f], improved[f] = sv, pt, True
            if _better(st, self.best_test[f], self.by):
                self.best_test[f], self.pred_test[f] = st, pt
        return improved


def _fold_class_weights(folds, truths, n_classes, tc):
    """(F, n_classes) loss weights from each fold's training recordings."""
    mode = tc.get("class_weight", "none")
    return jnp.stack(
        [class_weights(np.concatenate([truths[r] for r in fo[2]]), n_classes, mode) for fo in folds]
    )


# ----------------------------------------------------------------------------- stage 1
def _frame_logits(module, frame, mhi, kin, train):
    return module.classifier(module.frame_features(frame, mhi, kin, train))


def _frame_feats(module, frame, mhi, kin):
    return module.frame_features(frame, mhi, kin, False)


def _shift_aug(frames, mhi, key, s):
    if s <= 0:
        return frames, mhi
    d = jax.random.randint(key, (frames.shape[0], 2), -s, s + 1)
    roll = jax.vmap(lambda x, dd: jnp.roll(x, (dd[0], dd[1]), axis=(0, 1)))
    return roll(frames, d), roll(mhi, d)


def train_frame_model(variant, cfg, data, folds, truths, log=print):
    """Stage-1 / per-frame LOSO training of ``variant``; returns (selector, variables (F,...))."""
    tc = cfg.train
    model = EdSkResNet.from_config(cfg.model, variant=variant)
    tr_idx, tr_n = _index_table([fo[2] for fo in folds], data)
    etab = jnp.asarray(_eval_table(folds, data))
    h, w = data["frames"].shape[1:3]
    x0 = (jnp.zeros((1, h, w, 3), jnp.uint8), jnp.zeros((1, h, w)), data["kin"][:1])
    nf = len(folds)
    keys = jax.random.split(jax.random.PRNGKey(tc.seed), nf)
    variables = jax.jit(jax.vmap(lambda k: model.init(k, *x0, False, method=_frame_logits)))(keys)
    params = variables["params"]
    stats = variables.get("batch_stats", {})
    tx = optax.adam(tc.lr)
    opt = jax.vmap(tx.init)(params)
    bsz, shift = int(tc.batch_size), int(tc.augment_shift)
    cw = _fold_class_weights(folds, truths, int(cfg.model.num_actions), tc)

    # The data arrays are jit arguments, not closure constants (hundreds of MB of HLO).
    arrays = (data["frames"], data["mhi"], data["kin"], data["label"])

    def gather(arr, idx):
        return arr[0][idx], arr[1][idx].astype(jnp.float32), arr[2][idx]

    def step_one(params, stats, opt, idx_row, n, key, w, arr):
        kb, ka = jax.random.split(key)
        idx = idx_row[jax.random.randint(kb, (bsz,), 0, n)]
        f, m, k = gather(arr, idx)
        f, m = _shift_aug(f, m, ka, shift)
        y = arr[3][idx]

        def loss_fn(p):
            v = {"params": p, "batch_stats": stats} if stats else {"params": p}
            logits, upd = model.apply(
                v, f, m, k, True, method=_frame_logits, mutable=["batch_stats"]
            )
            ce = optax.softmax_cross_entropy_with_integer_labels(logits, y)
            return jnp.mean(ce * w[y]), upd.get("batch_stats", stats)

        (loss, new_stats), g = jax.value_and_grad(loss_fn, has_aux=True)(params)
        upd, opt = tx.update(g, opt, params)
        return optax.apply_updates(params, upd), new_stats, opt, loss

    @jax.jit
    def train_step(params, stats, opt, step, arr):
        ks = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(tc.seed + 1), step), nf)
        step_f = lambda p, s, o, i, n, k, w: step_one(p, s, o, i, n, k, w, arr)
        return jax.vmap(step_f)(params, stats, opt, tr_idx, tr_n, ks, cw)

    @jax.jit
    def predict(params, stats, idx, arr):  # idx (F, C) -> (F, C) argmax
        def one(p, s, i):
            v = {"params": p, "batch_stats": s} if s else {"params": p}
            return jnp.argmax(model.apply(v, *gather(arr, i), False, method=_frame_logits), -1)

        return jax.vmap(one)(params, stats, idx)

    def evaluate(params, stats):
        flat = etab.reshape(nf, -1)
        c = int(tc.eval_chunk)
        n = flat.shape[1]
        pad = (-n) % c
        flat = jnp.concatenate([flat, jnp.repeat(flat[:, -1:], pad, 1)], 1)
        out = [predict(params, stats, flat[:, s : s + c], arrays) for s in range(0, n + pad, c)]
        return np.asarray(jnp.concatenate(out, 1)[:, :n]).reshape(etab.shape)

    sel = _Selector(folds, data, truths, tc.get("select_by", "edit"))
    best = (params, stats, opt)
    t0 = time.time()
    for step in range(int(tc.steps)):
        params, stats, opt, loss = train_step(params, stats, opt, step, arrays)
        if (step + 1) % int(tc.eval_every) == 0 or step + 1 == int(tc.steps):
            imp = jnp.asarray(sel.update(evaluate(params, stats)))
            best = _where(imp, (params, stats, opt), best)
            if tc.reload_best:
                params, stats, opt = best
            log(
                f"  {variant} step {step + 1}: loss {float(jnp.mean(loss)):.3f} sel-edit "
                f"{np.mean([b['edit'] for b in sel.best_sel]):.1f} sel-acc "
                f"{np.mean([b['accuracy'] for b in sel.best_sel]):.3f} ({time.time() - t0:.0f} s)"
            )
    params, stats, _ = best
    v = {"params": params, "batch_stats": stats} if stats else {"params": params}
    return sel, v, model


# ----------------------------------------------------------------------------- stage 2
def _temporal(module, x, train, valid=None):
    return module.temporal(x, train, valid)


def stage1_features(cfg, data, stage1, model1):
    """Frozen stage-1 features (F, N, D) of every frame under each fold's stage-1 network."""
    nf, n_all = jax.tree_util.tree_leaves(stage1)[0].shape[0], int(data["label"].shape[0])
    arrays = (data["frames"], data["mhi"], data["kin"])
    feat_fn = jax.jit(
        lambda v, i, a: jax.vmap(
            lambda vv, ii: model1.apply(
                vv, a[0][ii], a[1][ii].astype(jnp.float32), a[2][ii], method=_frame_feats
            )
        )(v, i)
    )
    c = int(cfg.train.eval_chunk)
    chunks = []
    for s in range(0, n_all, c):
        i = jnp.minimum(jnp.arange(s, s + c), n_all - 1)
        chunks.append(feat_fn(stage1, jnp.broadcast_to(i, (nf, c)), arrays))
    return jnp.concatenate(chunks, 1)[:, :n_all]


def _late_weights(L: int, power: float) -> jnp.ndarray:
    """(L,) loss weight of each window position: ``((t + 1) / L) ** power`` (0: uniform),
    normalised to mean 1 (the newest position is the one evaluated)."""
    w = ((jnp.arange(L) + 1.0) / L) ** power
    return w / jnp.mean(w)


def train_tcn(cfg, data, folds, truths, stage1, model1, shift: int, log=print, feats=None):
    """Stage 2: the ED-TCN on frozen stage-1 features; returns (selector, full variables).

    Only the temporal stage's own parameters train; the frame classifier is stage 1's (the
    residual design corrects its logits). Training windows see feature noise
    (``train.tcn_feat_noise``: Gaussian, times each feature's std; ``tcn_feat_drop``:
    dropout), which gives the TCN frame evidence as wrong as on unseen recordings; the loss
    is weighted toward the newest positions (``tcn_late_power``) and by class
    (``class_weight``). ``feats``: precomputed :func:`stage1_features`.
    """
    tc = cfg.train
    model = EdSkResNet.from_config(cfg.model, variant="EdSkResNet")
    nf, n_all = len(folds), int(data["label"].shape[0])
    if feats is None:
        feats = stage1_features(cfg, data, stage1, model1)  # (F, N, D)
    L = int(cfg.model.seq_len)
    rec_of = np.repeat(np.arange(len(data["lens"])), data["lens"])
    start_of = jnp.asarray(data["start"][rec_of])
    t_of = jnp.asarray(np.arange(n_all) - data["start"][rec_of])
    len_of = jnp.asarray(data["lens"][rec_of])
    tr_idx, tr_n = _index_table([fo[2] for fo in folds], data)
    labels = data["label"]
    # Each fold's feature scale, over its training frames (for the feature noise).
    fsd = jnp.stack(
        [jnp.std(feats[f][tr_idx[f, : int(tr_n[f])]], axis=0) for f in range(nf)]
    )  # (F, D)
    cw = _fold_class_weights(folds, truths, int(cfg.model.num_actions), tc)
    late = _late_weights(L, float(tc.get("tcn_late_power", 0.0)))
    noise, drop = float(tc.get("tcn_feat_noise", 0.0)), float(tc.get("tcn_feat_drop", 0.0))

    def window(g, labels):
        """Feature indices (L,), target labels (L,), real-step mask (L,) of the window ending at g."""
        tt = t_of[g] - L + 1 + jnp.arange(L)
        src = start_of[g] + jnp.maximum(tt, 0)
        tgt = start_of[g] + jnp.minimum(jnp.maximum(tt, 0) + shift, len_of[g] - 1)
        return src, labels[tgt], tt >= 0

    keys = jax.random.split(jax.random.PRNGKey(tc.seed + 2), nf)
    x0 = jnp.zeros((1, L, feats.shape[-1]))
    params = jax.jit(jax.vmap(lambda k: model.init(k, x0, False, method=_temporal)["params"]))(keys)
    resid = bool(model.tcn_residual)
    # Residual: the frame classifier is stage 1's, frozen; else a new one reads the TCN.
    head = stage1["params"]["classifier"] if resid else {}
    params = {k: v for k, v in params.items() if k != "classifier" or not resid}
    steps = int(tc.tcn_steps)
    lr = float(tc.tcn_lr)
    if tc.get("tcn_schedule", "constant") == "cosine":
        lr = optax.warmup_cosine_decay_schedule(0.0, lr, max(1, steps // 20), steps, lr * 0.05)
    elif tc.get("tcn_schedule", "constant") != "constant":
        raise UserError(
            f"train.tcn_schedule must be 'constant' or 'cosine', got {tc.tcn_schedule!r}"
        )
    tx = optax.adam(lr)
    opt = jax.vmap(tx.init)(params)
    bsz = int(tc.tcn_batch_size)

    def apply(p, hd, x, valid, train, rng=None):
        v = {"params": {**p, "classifier": hd} if resid else p}
        rngs = {"dropout": rng} if rng is not None else None
        return model.apply(v, x, train, valid, method=_temporal, rngs=rngs)

    def step_one(params, opt, fe, hd, sd, w, idx_row, n, key, labels):
        kb, kd, kn, kp = jax.random.split(key, 4)
        g = idx_row[jax.random.randint(kb, (bsz,), 0, n)]
        src, y, mask = jax.vmap(lambda gg: window(gg, labels))(g)
        x = fe[src]
        if noise > 0:
            x = x + noise * sd * jax.random.normal(kn, x.shape)
        if drop > 0:
            x = x * jax.random.bernoulli(kp, 1.0 - drop, x.shape) / (1.0 - drop)

        def loss_fn(p):
            logits = apply(p, hd, x, mask, True, kd)
            ce = optax.softmax_cross_entropy_with_integer_labels(logits, y) * w[y]
            wt = mask * late
            return jnp.sum(ce * wt) / jnp.maximum(jnp.sum(wt), 1e-6)

        loss, g_ = jax.value_and_grad(loss_fn)(params)
        upd, opt = tx.update(g_, opt, params)
        return optax.apply_updates(params, upd), opt, loss

    @jax.jit
    def train_step(params, opt, step, feats, labels):
        ks = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(tc.seed + 3), step), nf)
        step_f = lambda p, o, fe, hd, sd, w, i, n, k: step_one(p, o, fe, hd, sd, w, i, n, k, labels)
        return jax.vmap(step_f)(params, opt, feats, head, fsd, cw, tr_idx, tr_n, ks)

    @jax.jit
    def predict(params, idx, feats, labels):  # (F, C) global frame ids -> last-step argmax
        def one(p, hd, fe, i):
            src, _, mask = jax.vmap(lambda gg: window(gg, labels))(i)
            return jnp.argmax(apply(p, hd, fe[src], mask, False)[:, -1], -1)

        return jax.vmap(one)(params, head, feats, idx)

    etab = jnp.asarray(_eval_table(folds, data))
    ce = max(1, min(int(tc.eval_chunk), 64))

    def evaluate(params):
        flat = etab.reshape(nf, -1)
        n = flat.shape[1]
        pad = (-n) % ce
        flat = jnp.concatenate([flat, jnp.repeat(flat[:, -1:], pad, 1)], 1)
        out = [predict(params, flat[:, s : s + ce], feats, labels) for s in range(0, n + pad, ce)]
        return np.asarray(jnp.concatenate(out, 1)[:, :n]).reshape(etab.shape)

    sel = _Selector(folds, data, truths, tc.get("select_by", "edit"))
    best = (params, opt)
    t0 = time.time()
    for step in range(steps):
        params, opt, loss = train_step(params, opt, step, feats, labels)
        if (step + 1) % int(tc.tcn_eval_every) == 0 or step + 1 == steps:
            imp = jnp.asarray(sel.update(evaluate(params)))
            best = _where(imp, (params, opt), best)
            if tc.reload_best:
                params, opt = best
            log(
                f"  EdSkResNet(+{shift}) step {step + 1}: loss {float(jnp.mean(loss)):.3f} sel-edit "
                f"{np.mean([b['edit'] for b in sel.best_sel]):.1f} sel-acc "
                f"{np.mean([b['accuracy'] for b in sel.best_sel]):.3f} ({time.time() - t0:.0f} s)"
            )
    full = {"params": {**stage1["params"], **best[0]}}
    if "batch_stats" in stage1:
        full["batch_stats"] = stage1["batch_stats"]
    return sel, full


# ----------------------------------------------------------------------------- reporting
def _summary(sel: _Selector, folds, truths, data):
    rows = {}
    for name, preds in (("val_selected", sel.pred_sel), ("test_selected", sel.pred_test)):
        per = []
        for f, (te, _, _) in enumerate(folds):
            s = _score(truths[te], preds[f])
            per.append({"fold": f, "test_recording": te, **s})
        keys = [k for k in per[0] if k not in ("fold", "test_recording")]
        order = np.argsort([p["accuracy"] for p in per], kind="stable")
        med = int(order[(len(order) - 1) // 2])
        rows[name] = {
            "folds": per,
            "mean": {k: float(np.mean([p[k] for p in per])) for k in keys},
            "std": {k: float(np.std([p[k] for p in per])) for k in keys},
            "median_fold": med,
            "median": {k: per[med][k] for k in keys},
            "test_predictions": [np.asarray(p).astype(int).tolist() for p in preds],
        }
    return rows


def _save(workdir, name, variables, fold):
    os.makedirs(os.path.join(workdir, "models"), exist_ok=True)
    one = jax.tree_util.tree_map(lambda a: np.asarray(a[fold]), variables)
    with open(os.path.join(workdir, "models", f"{name}.msgpack"), "wb") as f:
        f.write(flax.serialization.to_bytes(one))


# ----------------------------------------------------------------------------- entry point
def train_and_evaluate(cfg, workdir: str, log=print) -> dict:
    """LOSO training of ``cfg.train.variants`` (+ look-ahead rows); writes WORKDIR outputs."""
    tc = cfg.train
    bad = [v for v in tc.variants if v not in FRAME_VARIANTS + ("EdSkResNet",)]
    if bad:
        raise UserError(
            f"unknown train.variants {bad}: choose from {FRAME_VARIANTS + ('EdSkResNet',)}"
        )
    os.makedirs(workdir, exist_ok=True)
    t0 = time.time()
    recs = load_recordings(cfg, workdir)
    data = _stack(recs, cfg.model)
    truths = [r["action"] for r in recs]
    folds = _folds(len(recs), tc)
    fps = 10.0
    timing = {"data_s": time.time() - t0}
    log(
        f"SARAS: {len(recs)} recordings, {int(data['lens'].sum())} frames, {len(folds)} folds "
        f"({timing['data_s']:.0f} s to load and render)"
    )
    results, preds_for_plot, kept = {}, {}, {}
    todo = list(
        dict.fromkeys(
            [v for v in tc.variants if v in FRAME_VARIANTS]
            + (["skResNet"] if "EdSkResNet" in tc.variants else [])
        )
    )
    for v in todo:
        t1 = time.time()
        sel, variables, model1 = train_frame_model(v, cfg, data, folds, truths, log)
        timing[v] = time.time() - t1
        preds_for_plot[v] = sel.pred_sel
        if v in tc.variants:
            results[v] = _summary(sel, folds, truths, data)
            _save(workdir, v, variables, results[v]["val_selected"]["median_fold"])
        kept[v] = (variables, model1)
    if "EdSkResNet" in tc.variants:
        stage1, model1 = kept["skResNet"]
        feats = stage1_features(cfg, data, stage1, model1)
        for la in tc.lookahead_s:
            shift = int(round(la * fps))
            name = "EdSkResNet" if shift == 0 else f"EdSkResNet+{la:g}s"
            t1 = time.time()
            tr = [shifted(y, shift) for y in truths]
            sel, full = train_tcn(cfg, data, folds, tr, stage1, model1, shift, log, feats)
            timing[name] = time.time() - t1 + timing.get("skResNet", 0.0) * (shift == 0)
            results[name] = _summary(sel, folds, tr, data)
            _save(workdir, name, full, results[name]["val_selected"]["median_fold"])
            preds_for_plot[name] = sel.pred_sel
    out = {
        "recordings": len(recs),
        "frames": int(data["lens"].sum()),
        "folds": len(folds),
        "select_on": tc.select_on,
        "device": jax.devices()[0].device_kind,
        "seconds": timing,
        "rows": results,
    }
    if "EdSkResNet" in results:
        ed = results["EdSkResNet"]["val_selected"]
        out["confusion_EdSkResNet"] = (
            confusion([truths[te] for te, _, _ in folds], preds_for_plot["EdSkResNet"])
            .round(4)
            .tolist()
        )
        med = ed["median_fold"]
        te = folds[med][0]
        rib = [("ground truth", truths[te])]
        for name in ("skResNet", "EdSkResNet", "EdSkResNet+1s"):
            if name in preds_for_plot:
                rib.append((name, preds_for_plot[name][med]))
        _plots(workdir, np.asarray(out["confusion_EdSkResNet"]), rib)
    timing["total_s"] = time.time() - t0
    with open(os.path.join(workdir, "results.json"), "w") as f:
        json.dump(out, f, indent=1)
    return out


def streaming_latency(cfg, workdir: str, steps: int = 200) -> dict:
    """Per-step online latency (batch 1) of the kept EdSkResNet in the streaming predictor."""
    model = EdSkResNet.from_config(cfg.model, variant="EdSkResNet")
    h, w = (int(v) for v in cfg.model.image_size)
    frame = jnp.zeros((1, h, w, 3), jnp.uint8)
    kin = jnp.zeros((1, int(cfg.model.kin_dim)), jnp.float32)
    shapes = jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), frame[:, None], kin[:, None]))
    path = os.path.join(workdir, "models", "EdSkResNet.msgpack")
    variables = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes)
    if os.path.exists(path):
        with open(path, "rb") as f:
            variables = flax.serialization.from_bytes(variables, f.read())
    streamer = SarasStreamer(model)
    state = streamer.init(variables, 1)
    step = streamer.jit_step()
    for _ in range(5):
        state, out = step(state, frame, kin)
    jax.block_until_ready(out)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        state, out = step(state, frame, kin)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    ms = 1e3 * np.asarray(times)
    return {
        "batch": 1,
        "steps": steps,
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "device": jax.devices()[0].device_kind,
        "trained_weights": os.path.exists(path),
    }

"""Two-stage SPARTAN training: ``train_and_evaluate(cfg, workdir, data)``.

Schedule (SPARTAN paper): AdamW with weight decay 2e-4; stage 1 trains the
phase cross-entropy and the anticipation MSE at lr 1e-4, stage 2 adds the
per-arm verb and target cross-entropies at lr 5e-5; each stage warms up
linearly for ``warmup_epochs`` and then decays with a cosine. Both stages are
one jitted step and one optimizer: the stage is a function of the traced step
counter (the triplet loss weight and the joined lr schedule), so the stage
switch costs no recompilation and a checkpoint is just (step, params,
batch_stats, opt_state).

Batches are chunks of consecutive 1 Hz frames (:mod:`jspartan.data.windows`)
rendered on device with augmentation (or, with ``train.cache_draws`` > 0, read
as uint8 from the frame cache of :mod:`training.frame_cache`, rendered once); every frame of a chunk goes through the
backbone once and the C - T + 1 windows of the chunk are gathered from the
embeddings. Data parallelism: the batch axis is sharded over all local
devices (``jax.sharding``), parameters are replicated, and XLA inserts the
gradient all-reduce; BatchNorm statistics are those of the global batch.

Determinism: the batch of step s is a function of (seed, s) and the
augmentation key is ``fold_in(key, s)``, so a killed run resumed from its last
checkpoint ends with the same parameters as an uninterrupted one.
"""

from __future__ import annotations

import json
import os
import signal
import time

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P
from tqdm import tqdm

from common.errors import UserError
from jspartan.data import dataset as D
from jspartan.data import splits as S
from jspartan.data import windows as W
from jspartan.data.generate import generate
from jspartan.files import atomic_write_bytes
from training import checkpoint as ckpt
from training import evaluate as E
from training import frame_cache as FC
from training import pipeline as PL
from training.logs import MetricLogger
from training.train_state import TrainState, init_state

# Set to a step number to have the run SIGKILL itself right after that step (tests).
KILL_ENV = "JSPARTAN_FAULT_KILL_AT_STEP"


def schedule(tc: ml_collections.ConfigDict, steps_per_epoch: int):
    """Returns (lr schedule, stage-1 steps, total steps) of the two-stage plan."""
    s1 = int(round(tc.stage1_epochs * steps_per_epoch))
    s2 = int(round(tc.stage2_epochs * steps_per_epoch))
    if s1 + s2 <= 0:
        raise UserError("train.stage1_epochs + train.stage2_epochs must be positive")
    warm = max(1, int(round(tc.warmup_epochs * steps_per_epoch)))

    def stage(lr, n):
        w = min(warm, max(n - 1, 1))
        return optax.warmup_cosine_decay_schedule(0.0, lr, w, max(n, w + 1), end_value=0.0)

    sched = optax.join_schedules([stage(tc.lr1, s1), stage(tc.lr2, s2)], [s1])
    return sched, s1, s1 + s2


def losses(out: dict, labels: dict, w_trip, ant_weight: float) -> tuple[jax.Array, dict]:
    """Masked mean over windows of phase CE + w_ant * anticipation MSE + w_trip * triplet CE."""
    m = labels["mask"]
    denom = jnp.maximum(m.sum(), 1.0)
    mean = lambda x: (x * m).sum() / denom
    ce = optax.softmax_cross_entropy_with_integer_labels
    phase = ce(out["phase"], labels["phase"])
    ant = jnp.mean((out["anticipation"] - labels["ant"]) ** 2, axis=-1)
    verb = ce(PL.arm_stack(out, "verb"), labels["verb"]).mean(-1)
    target = ce(PL.arm_stack(out, "target"), labels["target"]).mean(-1)
    total = mean(phase + ant_weight * ant + w_trip * (verb + target))
    acc = mean((jnp.argmax(out["phase"], -1) == labels["phase"]).astype(jnp.float32))
    return total, {
        "loss": total,
        "loss_phase": mean(phase),
        "loss_ant": mean(ant),
        "loss_verb": mean(verb),
        "loss_target": mean(target),
        "phase_acc": acc,
    }


def make_train_step(model, cfg, tx, sched, stage1_steps: int):
    """Returns ``step(state, batch, key) -> (state, metrics)`` (not yet jitted)."""
    tc = cfg.train
    h, w = cfg.model.image_size
    windows = jnp.asarray(W.window_index(tc.chunk_len, cfg.model.long_len))
    randomize = bool(tc.augment)

    def step(state: TrainState, batch: dict, key: jax.Array):
        kr, kd = jax.random.split(jax.random.fold_in(key, state.step))
        if "frames" in batch:  # uint8 frames of the frame cache (training.frame_cache)
            images = batch["frames"]
        else:
            images = PL.render_batch(batch["states"], kr, h, w, randomize, tc.renderer)
        b, c = images.shape[:2]
        flat = images.reshape((b * c,) + images.shape[2:])
        w_trip = tc.triplet_weight * (state.step >= stage1_steps).astype(jnp.float32)

        def loss_fn(params):
            emb, upd = model.apply(
                {"params": params, "batch_stats": state.batch_stats},
                flat,
                True,
                method=model.embed,
                mutable=["batch_stats"],
            )
            out = PL.window_outputs(
                model,
                {"params": params},
                emb.reshape(b, c, -1),
                windows,
                True,
                rngs={"dropout": kd},
            )
            loss, metrics = losses(out, batch["labels"], w_trip, tc.ant_weight)
            return loss, (metrics, upd.get("batch_stats", state.batch_stats))

        grads, (metrics, bstats) = jax.grad(loss_fn, has_aux=True)(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        metrics = dict(metrics, lr=sched(state.step), grad_norm=optax.global_norm(grads))
        new = TrainState(state.step + 1, params, bstats, opt_state)
        return new, metrics

    return step


def data_mesh() -> Mesh:
    return Mesh(np.asarray(jax.local_devices()), ("data",))


def ensure_data(cfg, workdir: str, data: str | None, progress: bool) -> str:
    """The dataset directory; ``workdir/data`` is generated from ``cfg`` when ``data`` is None."""
    if data is not None:
        return data
    data = os.path.join(workdir, "data")

    gen = ml_collections.ConfigDict(cfg.to_dict())
    for k in ("model", "train"):  # the generator's config has neither
        del gen[k]
    if D.read_manifest(data) is None or len(D.read_manifest(data)["episodes"]) < cfg.episodes:
        generate(gen, data, progress=progress)
    return data


def train(cfg, workdir: str, data: str, progress: bool = True) -> dict:
    """Runs (or resumes) the schedule in ``workdir``; returns {state, model, split, ...}."""
    manifest = D.open_dataset(data)
    if manifest.get("task") != "spartan":
        raise UserError(f"dataset '{data}' is for task '{manifest.get('task')}', not spartan")
    ckpt.claim_workdir(workdir, cfg, data, manifest)
    tc, mc = cfg.train, cfg.model
    split = S.make_split(manifest, tc.split, tc.split_seed, n_users_out=tc.n_users_out)
    fps, label_hz = float(manifest["fps"]), float(manifest["label_hz"])
    eps = W.load_episodes(data, split["train"], mc.num_phases, mc.horizon, fps)
    model = PL.build_model(cfg)
    mesh = data_mesh()
    n_dev = mesh.devices.size
    if tc.batch_size % n_dev:
        raise UserError(
            f"train.batch_size {tc.batch_size} is not a multiple of the {n_dev} "
            f"local devices: set train.batch_size={n_dev * max(1, tc.batch_size // n_dev)}"
        )
    cache = None
    if int(tc.cache_draws) > 0:
        cache = FC.FrameCache.open(data, cfg, manifest)
        cache.ensure(
            cfg, data, split["train"], log=(lambda m: print(m, flush=True)) if progress else None
        )
    sampler = W.ChunkSampler(
        eps,
        tc.batch_size,
        tc.chunk_len,
        mc.long_len,
        fps,
        label_hz,
        seed=tc.seed,
        offset_jitter=tc.offset_jitter,
        draw_offsets=None if cache is None else cache.offsets,
    )
    ids = [e["index"] for e in eps]
    batch_of = (
        sampler.batch
        if cache is None
        else (lambda s: FC.cached_batch(cache, sampler.batch(s), ids))
    )
    sched, s1, total = schedule(tc, sampler.steps_per_epoch)
    if tc.max_steps > 0:
        total = min(total, int(tc.max_steps))
    tx = optax.adamw(sched, weight_decay=tc.weight_decay)
    key = jax.random.PRNGKey(tc.seed)
    k_init, k_step = jax.random.split(key)
    repl, shard = NamedSharding(mesh, P()), NamedSharding(mesh, P("data"))
    state = jax.device_put(init_state(model, cfg, k_init, tx), repl)
    mgr = ckpt.manager(workdir, tc.checkpoint_every, tc.keep_checkpoints)
    restored = ckpt.restore(mgr, state, set_aside=True)
    if restored is not None:
        state = jax.device_put(restored, repl)
    start = int(state.step)
    step_fn = jax.jit(
        make_train_step(model, cfg, tx, sched, s1),
        in_shardings=(repl, shard, repl),
        out_shardings=(repl, repl),
        donate_argnums=0,
    )
    logger = MetricLogger(workdir, start)

    bar = tqdm(
        total=total,
        initial=start,
        unit="step",
        desc=f"train {mc.name}",
        disable=not progress,
        dynamic_ncols=True,
    )
    t0, last = time.time(), None
    kill_at = int(os.environ.get(KILL_ENV, "-1"))
    for s in range(start, total):
        state, metrics = step_fn(state, batch_of(s), k_step)
        done = s + 1
        if done % tc.log_every == 0 or done == total:
            last = {k: float(v) for k, v in jax.device_get(metrics).items()}
            last["stage"] = 1 if s < s1 else 2
            logger.write(done, last)
            bar.set_postfix(
                loss=f"{last['loss']:.3f}", acc=f"{last['phase_acc']:.2f}", stage=last["stage"]
            )
        if done % tc.checkpoint_every == 0 and done < total:
            ckpt.save(mgr, done, state)
        if done == kill_at:  # fault injection for the crash-safety test
            os.kill(os.getpid(), signal.SIGKILL)
        bar.update(1)
    bar.close()
    if mgr.latest_step() != total:
        ckpt.save(mgr, total, state, force=True)
    logger.close()
    mgr.close()
    info = {
        "steps": total,
        "stage1_steps": s1,
        "steps_per_epoch": sampler.steps_per_epoch,
        "resumed_from": start,
        "seconds": round(time.time() - t0, 2),
        "devices": n_dev,
        "backend": jax.default_backend(),
        "last": last,
    }
    return {"state": state, "model": model, "split": split, "info": info}


def train_and_evaluate(cfg, workdir: str, data: str | None = None, progress: bool = True) -> dict:
    """Trains (or fits the prior), evaluates on the test split, writes ``eval.json``."""
    os.makedirs(workdir, exist_ok=True)
    data = ensure_data(cfg, workdir, data, progress)
    if cfg.model.name == "prior":
        manifest = D.open_dataset(data)
        ckpt.claim_workdir(workdir, cfg, data, manifest)
        t0 = time.time()
        result = E.evaluate_prior(cfg, data, manifest)
        info = {"steps": 0, "seconds": round(time.time() - t0, 2)}
    else:
        out = train(cfg, workdir, data, progress)
        variables = {"params": out["state"].params, "batch_stats": out["state"].batch_stats}
        sp = out["split"]
        result = E.evaluate_model(cfg, out["model"], variables, data, sp["test"], sp["train"])
        info = out["info"]
    result["train"] = info
    E.save_predictions(os.path.join(workdir, "predictions.npz"), result.pop("predictions"))
    atomic_write_bytes(
        os.path.join(workdir, "eval.json"), json.dumps(result, indent=1, sort_keys=True).encode()
    )
    return result

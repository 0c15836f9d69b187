"""Streaming (per-frame) predictors for SpartanNet and EdSkResNet.

Each predictor is a pair of pure functions over an immutable state::

    streamer = SpartanStreamer(model)             # static: the Flax module
    state = streamer.init(variables, batch_size)  # buffers empty, count 0
    state, out = jax.jit(streamer.step)(state, frame)            # (B, H, W, 3)
    state, out = jax.jit(saras.step)(state, frame, kinematics)   # + (B, kin_dim)

Use ``streamer.jit_step()`` in a control loop: jitted with the state's buffers
donated (updated in place, not copied every frame) and the variables it carries
passed read-only apart from them (fewer arrays through every call).

A new frame costs one backbone pass: the state keeps a buffer of per-frame
embeddings (SpartanNet: the last T projected embeddings; EdSkResNet: the last
``seq_len`` spatial-kinematic features, plus the previous grey frame, the
MHI age counter and the kinematic window), and the cheap temporal part is
recomputed over the buffer.

**Padding rule** (identical to the full-window forward, see
:mod:`jspartan.models.inputs`): on an episode's first frame every slot of
every buffer is filled with that frame's entry, as if the scene had been still
before it. Hence ``step`` output at step t equals the full-window forward on
``frames[: t + 1]`` (left-padded by repeating frame 0) at its last step, for
every t including the warm-up steps before the buffer is full. The full
forward of a SpartanNet window ending at t is ``model(causal_window(frames, t, T))``.

**Causal phase smoothing**: ``SpartanStreamer(model, phase_filter=f)`` with a
:class:`jspartan.models.phase_filter.PhaseFilter` (the shipped weights carry one) also
returns ``phase_filtered`` (B, P), the HMM forward filter's posterior over the phases
given every frame so far (feed frames at the label rate it was calibrated at, 1 Hz); the
state keeps its log belief. One 6x6 matrix-vector product per frame: the step's latency
is the network's.

By default BatchNorm is folded into the backbone convolutions at ``init``
(inference only; same outputs to rounding, fewer memory passes), and the
weights are cast once to the model's compute ``dtype``. ``count`` is
per batch entry; set an entry's count to 0 to restart that episode.
"""

from __future__ import annotations

from typing import Any

import flax.struct as struct
import jax
import jax.numpy as jnp

from common.errors import UserError
from jspartan.models import inputs, mhi
from jspartan.models.fold import fold_batchnorm
from jspartan.models.saras import EdSkResNet
from jspartan.models.spartan import SpartanNet

__all__ = ["SarasStreamState", "SarasStreamer", "SpartanStreamState", "SpartanStreamer"]


def _push(buf: jax.Array, new: jax.Array, first: jax.Array) -> jax.Array:
    """Appends ``new`` (B, ...) to ``buf`` (B, L, ...), or fills it where ``first``."""
    rolled = jnp.concatenate([buf[:, 1:], new[:, None].astype(buf.dtype)], axis=1)
    filled = jnp.broadcast_to(new[:, None].astype(buf.dtype), buf.shape)
    sel = first.reshape((-1,) + (1,) * (buf.ndim - 1))
    return jnp.where(sel, filled, rolled)


def _prepare(model, variables, fold_bn: bool):
    if fold_bn and not model.fused_backbone:
        if "batch_stats" not in variables:
            raise UserError("variables hold no batch_stats: pass model.init/train output")
        variables = fold_batchnorm(variables)
    # Inference weights are cast once to the compute dtype (bf16 on GPU) rather than on
    # every frame; device arrays, so that the first and later states hash alike.
    dt = jnp.dtype(model.dtype)

    def cast(a):
        a = jnp.asarray(a)
        return a.astype(dt) if jnp.issubdtype(a.dtype, jnp.floating) else a

    out = {k: jax.tree.map(jnp.asarray, v) for k, v in variables.items()}
    out["params"] = jax.tree.map(cast, variables["params"])  # not the BN running stats
    return out


def _check_frame(frame: jax.Array, image_size, batch: int) -> None:
    inputs.check_frames(frame, "frame", image_size, ndim=4)
    if frame.shape[0] != batch:
        raise UserError(f"frame has batch {frame.shape[0]} but the state was built for {batch}")


class _Streamer:
    def jit_step(self):
        """``step`` jitted for a control loop: the same ``(state, frame[, kinematics]) ->
        (state, out)``, with the state's buffers donated (updated in place) and its
        ``variables`` passed apart, read-only and not returned.

        Why apart: a call's host cost grows with the arrays it takes and gives back, and the
        variables are most of them (a ResNet-18 SpartanNet state holds 225 arrays, all but
        two of them weights). Donating and returning them costs a new array object per
        weight per frame for values that never change; passed apart, the returned state
        holds the caller's own ``variables`` object. On a 2-core CPU with the tiny network
        this cut the per-frame host time by ~35 % (docs/BENCHMARKS.md, "Models")."""
        step = self.step

        def body(variables, rest, *inputs):
            new, out = step(rest.replace(variables=variables), *inputs)
            return new.replace(variables=None), out

        inner = jax.jit(body, donate_argnums=1)

        def call(state, *inputs):
            new, out = inner(state.variables, state.replace(variables=None), *inputs)
            return new.replace(variables=state.variables), out

        call._cache_size = inner._cache_size  # compiles so far (tests: no recompilation)
        return call


@struct.dataclass
class SpartanStreamState:
    """Fields: ``variables`` (model variables, BN folded); ``emb`` (B, T, d)
    embedding buffer, oldest first; ``count`` (B,) int32 frames seen; ``belief`` (B, P)
    the phase filter's log belief (unused without a filter)."""

    variables: Any
    emb: jax.Array
    count: jax.Array
    belief: jax.Array | None = None


class SpartanStreamer(_Streamer):
    """Per-frame SpartanNet predictor (see the module docstring)."""

    def __init__(self, model: SpartanNet, fold_bn: bool = True, phase_filter=None):
        self.model = model
        self.fold_bn = fold_bn
        self.phase_filter = phase_filter
        if phase_filter is not None and phase_filter.num_phases != model.num_phases:
            raise UserError(
                f"phase filter of {phase_filter.num_phases} phases for a network of "
                f"{model.num_phases}: refit it on this network's labels"
            )
        self._run = model.clone(fused_backbone=True) if fold_bn else model

    def init(self, variables: Any, batch_size: int) -> SpartanStreamState:
        """Empty state for ``batch_size`` streams, holding ``variables``."""
        variables = _prepare(self.model, variables, self.fold_bn)
        m = self.model
        return SpartanStreamState(
            variables=variables,
            emb=jnp.zeros((batch_size, m.long_len, m.d_model), jnp.float32),
            count=jnp.zeros((batch_size,), jnp.int32),
            belief=jnp.zeros((batch_size, m.num_phases), jnp.float32),
        )

    def step(
        self, state: SpartanStreamState, frame: jax.Array, kinematics: jax.Array | None = None
    ) -> tuple[SpartanStreamState, dict[str, jax.Array]]:
        """Consumes one frame (B, H, W, 3); returns the new state and last-step outputs
        (``phase``, ``anticipation``, ``verb_left``, ... as in ``SpartanNet.temporal``;
        with a phase filter also ``phase_filtered``, see the module docstring).
        ``kinematics`` is ignored (SpartanNet is vision only)."""
        del kinematics
        _check_frame(frame, self.model.image_size, state.emb.shape[0])
        m, v = self._run, state.variables
        first = state.count == 0
        e = m.apply(v, frame, method=SpartanNet.embed)
        emb = _push(state.emb, e, first)
        out = m.apply(v, emb, method=SpartanNet.temporal)
        new = state.replace(emb=emb, count=state.count + 1)
        if self.phase_filter is not None:
            probs = jax.nn.softmax(out["phase"].astype(jnp.float32), axis=-1)
            belief = self.phase_filter.step(state.belief, probs, first)
            out = dict(out, phase_filtered=jnp.exp(belief))
            new = new.replace(belief=belief)
        return new, out


@struct.dataclass
class SarasStreamState:
    """Fields: ``variables``; ``prev_gray`` (B, H, W) last grey frame; ``age`` (B, H, W)
    int32 steps since each pixel moved; ``kin`` (B, kin_window, kin_dim) kinematic
    window; ``feats`` (B, seq_len, F) feature buffer; ``count`` (B,) int32."""

    variables: Any
    prev_gray: jax.Array
    age: jax.Array
    kin: jax.Array
    feats: jax.Array
    count: jax.Array


class SarasStreamer(_Streamer):
    """Per-frame EdSkResNet (or ablation) predictor (see the module docstring)."""

    def __init__(self, model: EdSkResNet, fold_bn: bool = True):
        self.model = model
        self.fold_bn = fold_bn and model.uses_image
        self._run = model.clone(fused_backbone=True) if self.fold_bn else model

    def feature_dim(self) -> int:
        """Width of the per-frame feature the temporal model reads (backbone + kinematics)."""
        m = self.model
        if m.variant == "kClass":
            return m.kclass_hidden
        return m.image_feature_dim() + (m.kin_features if m.uses_kinematics else 0)

    def init(self, variables: Any, batch_size: int) -> SarasStreamState:
        """Empty state for ``batch_size`` streams, holding ``variables``."""
        variables = _prepare(self.model, variables, self.fold_bn)
        m = self.model
        h, w = m.image_size
        return SarasStreamState(
            variables=variables,
            prev_gray=jnp.zeros((batch_size, h, w), jnp.float32),
            age=jnp.full((batch_size, h, w), m.mhi_window, jnp.int32),
            kin=jnp.zeros((batch_size, m.kin_window, m.kin_dim), jnp.float32),
            feats=jnp.zeros((batch_size, m.seq_len, self.feature_dim()), jnp.float32),
            count=jnp.zeros((batch_size,), jnp.int32),
        )

    def step(
        self, state: SarasStreamState, frame: jax.Array, kinematics: jax.Array
    ) -> tuple[SarasStreamState, dict[str, jax.Array]]:
        """Consumes one frame (B, H, W, 3) and kinematics sample (B, kin_dim).

        Returns:
          new state and ``logits``/``probs`` (B, num_actions) of the newest step,
          ``action`` (B,) argmax and ``confidence`` (B,) its probability (the
          supervisor's alpha).
        """
        m = self.model
        b = state.count.shape[0]
        _check_frame(frame, m.image_size, b)
        inputs.check_kinematics(kinematics, "kinematics", m.kin_dim, (b,))
        first = state.count == 0
        gray = mhi.grayscale(inputs.to_unit(frame))
        prev = jnp.where(first[:, None, None], gray, state.prev_gray)
        age0 = jnp.where(first[:, None, None], m.mhi_window, state.age)
        age = mhi.update_age(age0, prev, gray, m.mhi_window, m.mhi_threshold)
        kin = _push(state.kin, kinematics.astype(jnp.float32), first)
        v = state.variables
        f = self._run.apply(
            v, frame, mhi.mhi_from_age(age, m.mhi_window), kin, method=EdSkResNet.frame_features
        )
        feats = _push(state.feats, f, first)
        seen = jnp.minimum(state.count + 1, m.seq_len)  # real steps in the buffer
        valid = jnp.arange(m.seq_len)[None] >= m.seq_len - seen[:, None]
        logits = self._run.apply(v, feats, False, valid, method=EdSkResNet.temporal)[:, -1]
        probs = jax.nn.softmax(logits, axis=-1)
        out = {
            "logits": logits,
            "probs": probs,
            "action": jnp.argmax(probs, axis=-1),
            "confidence": jnp.max(probs, axis=-1),
        }
        new = state.replace(prev_gray=gray, age=age, kin=kin, feats=feats, count=state.count + 1)
        return new, out

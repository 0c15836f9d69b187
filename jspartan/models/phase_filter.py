"""Causal smoothing of the online phase output: an HMM forward filter over the six phases.

The network's per-frame phase posterior flickers between neighbouring phases; a robot
reading it online sees false transitions. :class:`PhaseFilter` treats the phases as the
hidden states of a hidden Markov model at the label rate (1 Hz) and keeps, per stream,
the belief ``b_t(z) = p(z_t = z | x_1..x_t)`` (the forward filter, causal: frame t uses
frames <= t only)::

    b_t  ∝  e_t ⊙ (Aᵀ b_{t-1}),     b_0 ∝ e_0 ⊙ π_0,
    e_t(z) = p_t(z) ** beta            (the network's posterior, tempered)

(``divide_prior=True`` uses ``(p_t / π) ** beta``, the hybrid-HMM scaled likelihood; it
boosts the rare 5-second final phase a hundredfold and scored worse.) Calibration
(:meth:`PhaseFilter.fit`) is counting on the training episodes' 1 Hz labels: ``A`` from
consecutive label pairs, ``π_0`` from each episode's first label, ``π`` from all labels,
each with ``pseudo`` counts per cell (a backward or skipped transition is rare, never
impossible). At 1 Hz a phase of ~70 s has a self-transition of ~0.986: leaving it costs
~4.3 nats of (tempered) evidence; with ``beta = 0.1`` a network that is sure of a new
phase (p 0.95 against 0.02) adds ~0.4 nats a frame, so the output follows a sustained
change within a few seconds and ignores flicker. The defaults (``beta`` 0.1, ``pseudo``
0.01, no prior division) were chosen on training episodes' predictions of the shipped
network; the comparison with the alternatives is in docs/RESULTS.md ("Causal phase output").

The filter is a 6x6 matrix-vector product per frame, in numpy (:meth:`filter`, whole
episodes) and in JAX (:meth:`step`, inside :class:`jspartan.streaming.SpartanStreamer`):
the streaming latency is unchanged. ``to_dict``/``from_dict`` keep it in JSON (a weights
file's ``info``, a workdir's ``eval.json``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.errors import UserError

__all__ = ["PhaseFilter", "hysteresis", "moving_average"]

_FLOOR = 1e-6  # network probabilities below this count as this (log of 0 is -inf)
_ZERO = 1e-30  # a removed transition (finite logs: JSON, float32)
# Defaults of PhaseFilter.fit (the comparison that chose them: docs/RESULTS.md, "Causal phase
# output").
BETA = 0.1
PSEUDO = 0.01
BACKWARD = True
DIVIDE_PRIOR = False


def _log_normalize(x: np.ndarray, axis: int = -1) -> np.ndarray:
    m = np.max(x, axis=axis, keepdims=True)
    return x - (m + np.log(np.sum(np.exp(x - m), axis=axis, keepdims=True)))


@dataclass(frozen=True)
class PhaseFilter:
    """log_trans (P, P) row-stochastic log A; log_init (P,) log π_0; log_prior (P,) log π;
    beta: the emission exponent."""

    log_trans: np.ndarray
    log_init: np.ndarray
    log_prior: np.ndarray
    beta: float = 1.0

    @property
    def num_phases(self) -> int:
        return int(self.log_init.shape[0])

    @classmethod
    def fit(
        cls,
        phase_labels,
        num_phases: int,
        beta: float = BETA,
        pseudo: float = PSEUDO,
        backward: bool = BACKWARD,
        divide_prior: bool = DIVIDE_PRIOR,
    ) -> PhaseFilter:
        """Counts transitions, first labels and label frequencies of ``phase_labels`` (a list
        of per-episode 1 Hz phase arrays) with ``pseudo`` counts per cell.

        ``backward=False`` removes the transitions to an earlier phase (the phases only move
        forward: a wrong advance is then kept); ``divide_prior=False`` uses the network's
        posterior itself as the emission (no division by the label frequencies)."""
        seqs = [np.asarray(p, np.int64).ravel() for p in phase_labels]
        if not seqs or not all(len(s) for s in seqs):
            raise UserError("PhaseFilter.fit needs at least one non-empty labelled episode")
        lo, hi = min(int(s.min()) for s in seqs), max(int(s.max()) for s in seqs)
        if lo < 0 or hi >= num_phases:
            raise UserError(f"phase labels span {lo}..{hi}, outside 0..{num_phases - 1}")
        trans = np.full((num_phases, num_phases), pseudo, np.float64)
        init = np.full(num_phases, pseudo, np.float64)
        prior = np.full(num_phases, pseudo, np.float64)
        for s in seqs:
            np.add.at(trans, (s[:-1], s[1:]), 1.0)
            init[s[0]] += 1.0
            prior += np.bincount(s, minlength=num_phases)
        if not backward:
            trans = np.triu(trans)
        logs = lambda x: np.log(np.maximum(x / x.sum(-1, keepdims=True), _ZERO))
        log_prior = logs(prior) if divide_prior else np.full(num_phases, -np.log(num_phases))
        return cls(logs(trans), logs(init), log_prior, float(beta))

    def replace(self, **kw) -> PhaseFilter:
        d = dict(
            log_trans=self.log_trans,
            log_init=self.log_init,
            log_prior=self.log_prior,
            beta=self.beta,
        )
        d.update(kw)
        return PhaseFilter(**d)

    def to_dict(self) -> dict:
        return {
            "log_trans": np.asarray(self.log_trans).tolist(),
            "log_init": np.asarray(self.log_init).tolist(),
            "log_prior": np.asarray(self.log_prior).tolist(),
            "beta": float(self.beta),
        }

    @classmethod
    def from_dict(cls, d: dict) -> PhaseFilter:
        try:
            f = cls(
                np.asarray(d["log_trans"], np.float64),
                np.asarray(d["log_init"], np.float64),
                np.asarray(d["log_prior"], np.float64),
                float(d.get("beta", 1.0)),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise UserError(f"not a phase filter ({e}): write it with PhaseFilter.to_dict") from e
        p = f.num_phases
        if f.log_trans.shape != (p, p) or f.log_prior.shape != (p,):
            raise UserError(
                f"phase filter shapes {f.log_trans.shape}, {f.log_init.shape}, "
                f"{f.log_prior.shape} do not agree: refit it with PhaseFilter.fit"
            )
        return f

    def _emission(self, probs) -> np.ndarray:
        return self.beta * (np.log(np.maximum(probs, _FLOOR)) - self.log_prior)

    def filter(self, probs) -> np.ndarray:
        """The filtered posterior (T, P) of one episode's per-frame probabilities (T, P)."""
        probs = np.asarray(probs, np.float64)
        if probs.ndim != 2 or probs.shape[1] != self.num_phases:
            raise UserError(
                f"phase probabilities must be (frames, {self.num_phases}), got {probs.shape}"
            )
        e = self._emission(probs)
        out = np.empty_like(e)
        b = _log_normalize(self.log_init + e[0])
        out[0] = b
        for t in range(1, len(e)):
            pred = np.logaddexp.reduce(b[:, None] + self.log_trans, axis=0)
            b = _log_normalize(pred + e[t])
            out[t] = b
        return np.exp(out)

    def init_belief(self, batch_size: int):
        """The JAX belief state of ``batch_size`` streams (log π_0 each; replaced on frame 0)."""
        import jax.numpy as jnp

        return jnp.broadcast_to(
            jnp.asarray(self.log_init, jnp.float32), (batch_size, self.num_phases)
        )

    def step(self, log_belief, probs, first):
        """One JAX filter step: ``log_belief`` (B, P), ``probs`` (B, P) the network's posterior,
        ``first`` (B,) bool (an episode's first frame). Returns the new log belief."""
        import jax
        import jax.numpy as jnp

        e = self.beta * (
            jnp.log(jnp.maximum(probs.astype(jnp.float32), _FLOOR))
            - jnp.asarray(self.log_prior, jnp.float32)
        )
        trans = jnp.asarray(self.log_trans, jnp.float32)
        pred = jax.nn.logsumexp(log_belief[:, :, None] + trans[None], axis=1)
        prev = jnp.where(first[:, None], jnp.asarray(self.log_init, jnp.float32)[None], pred)
        return jax.nn.log_softmax(prev + e, axis=-1)


def moving_average(probs, window: int) -> np.ndarray:
    """Causal mean of the last ``window`` frames' probabilities (T, P) (fewer at the start)."""
    probs = np.asarray(probs, np.float64)
    c = np.cumsum(np.concatenate([np.zeros((1, probs.shape[1])), probs]), axis=0)
    t = np.arange(1, len(probs) + 1)
    lo = np.maximum(t - window, 0)
    return (c[t] - c[lo]) / (t - lo)[:, None]


def hysteresis(pred, hold: int) -> np.ndarray:
    """Causal debouncing of per-frame labels: the output switches to a new label only once
    the raw label has differed from the output for ``hold`` frames in a row and agreed
    with itself over them."""
    pred = np.asarray(pred)
    out = np.empty_like(pred)
    cur, run, cand = pred[0], 0, pred[0]
    for t, p in enumerate(pred):
        if p == cur:
            run = 0
        elif p == cand and run:
            run += 1
        else:
            cand, run = p, 1
        if run >= hold:
            cur, run = cand, 0
        out[t] = cur
    return out

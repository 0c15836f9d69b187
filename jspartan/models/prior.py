"""The phase-prior baseline: what knowing the clock is worth.

:class:`PhasePrior` sees no image: per elapsed-time bin it predicts the training
frequency of each phase, verb and target and the mean anticipation target. On a task
with a fixed phase order it sets the floor a network must clear, and
:func:`clock_scores` says how much of a dataset's phase labels it explains
(``jspartan stats`` reports it for every dataset). Pure numpy.
"""

from __future__ import annotations

import numpy as np
from flax import struct

from jspartan.metrics.anticipation import anticipation_mae
from jspartan.metrics.phase import phase_metrics


@struct.dataclass
class PhasePrior:
    """Training statistics per elapsed-time bin (all arrays over bins on axis 0).

    Fields:
      phase: (nb, C) phase frequencies. ant: (nb, C) mean anticipation (min).
      verb: (nb, 2, V) and target: (nb, 2, U) per-arm frequencies.
      bin_s: () bin width in seconds (static).
    """

    phase: np.ndarray
    ant: np.ndarray
    verb: np.ndarray
    target: np.ndarray
    bin_s: float = struct.field(pytree_node=False, default=10.0)

    @classmethod
    def fit(
        cls, episodes, label_hz: float, bin_s: float, n_phases: int, n_verbs: int, n_targets: int
    ) -> PhasePrior:
        """Fits on label-rate episodes: dicts with ``phase`` (n,), ``ant`` (n, C), ``verb``/``target`` (n, 2)."""
        nb = 1 + max(int(len(e["phase"]) / label_hz // bin_s) for e in episodes)
        ph, ant = np.zeros((nb, n_phases)), np.zeros((nb, n_phases))
        vb, tg, cnt = np.zeros((nb, 2, n_verbs)), np.zeros((nb, 2, n_targets)), np.zeros(nb)
        for e in episodes:
            b = _bins(len(e["phase"]), label_hz, bin_s, nb)
            np.add.at(ph, (b, e["phase"]), 1.0)
            np.add.at(ant, b, e["ant"])
            np.add.at(cnt, b, 1.0)
            for arm in range(2):
                np.add.at(vb, (b, arm, e["verb"][:, arm]), 1.0)
                np.add.at(tg, (b, arm, e["target"][:, arm]), 1.0)
        # Bins no training episode reached (long test episodes) copy the last seen bin.
        seen = np.flatnonzero(cnt)
        fill = seen[np.maximum(np.searchsorted(seen, np.arange(nb), side="right") - 1, 0)]
        c = np.maximum(cnt, 1.0)
        norm = lambda a: a / c.reshape((-1,) + (1,) * (a.ndim - 1))
        return cls(norm(ph)[fill], norm(ant)[fill], norm(vb)[fill], norm(tg)[fill], float(bin_s))

    def predict(self, n: int, label_hz: float) -> dict[str, np.ndarray]:
        """Predictions for the n label-rate frames of an episode (same keys as the networks)."""
        b = _bins(n, label_hz, self.bin_s, len(self.phase))
        return {
            "phase_probs": self.phase[b],
            "anticipation": self.ant[b],
            "verb_probs": self.verb[b],
            "target_probs": self.target[b],
        }


def _bins(n: int, label_hz: float, bin_s: float, nb: int) -> np.ndarray:
    return np.minimum((np.arange(n) / label_hz // bin_s).astype(int), nb - 1)


def clock_scores(train: list, test: list, label_hz: float, bin_s: float, horizon: float) -> dict:
    """Fits the prior on ``train`` and scores ``test`` (label-rate episode dicts with
    ``phase`` (n,), ``ant`` (n, C) in minutes, ``verb``/``target`` (n, 2)): the video-wise
    phase accuracy (as ``jspartan eval`` reports it) and the anticipation wMAE in minutes
    at ``horizon``."""
    n_phases = train[0]["ant"].shape[1]
    n_verbs = 1 + max(int(e["verb"].max()) for e in train + test)
    n_targets = 1 + max(int(e["target"].max()) for e in train + test)
    prior = PhasePrior.fit(train, label_hz, bin_s, n_phases, n_verbs, n_targets)
    preds = [prior.predict(len(e["phase"]), label_hz) for e in test]
    y = np.concatenate([e["phase"] for e in test])
    p = np.concatenate([np.argmax(q["phase_probs"], -1) for q in preds])
    vid = np.concatenate([np.full(len(e["phase"]), i) for i, e in enumerate(test)])
    acc = phase_metrics(y, p, n_phases, vid, mode="video")["accuracy"]
    ant = anticipation_mae(
        np.concatenate([e["ant"] for e in test]),
        np.concatenate([q["anticipation"] for q in preds]),
        horizon,
    )
    return {"phase_accuracy": float(acc), "wMAE": float(ant["wMAE"])}

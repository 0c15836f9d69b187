"""SARAS result figures: the confusion matrix and Fig. 6-style segmentation ribbons."""

from __future__ import annotations

import os

import numpy as np

from sims import saras_operator_modes as SOM


def confusion(truths: list, preds: list, n: int = SOM.N_ACTIONS) -> np.ndarray:
    """Row-normalised confusion matrix (n, n): rows true, columns predicted."""
    cm = np.zeros((n, n))
    for y, p in zip(truths, preds):
        np.add.at(cm, (y, p), 1)
    return cm / np.maximum(cm.sum(1, keepdims=True), 1)


def plots(workdir, cm, ribbons):
    """Writes WORKDIR/confusion.png and WORKDIR/ribbons.png (ribbons: [(name, (T,) ids)])."""
    import matplotlib  # heavy: matplotlib, only for plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    fig, ax = plt.subplots(figsize=(5, 4.5))
    im = ax.imshow(cm, vmin=0, vmax=1, cmap="Blues")
    ax.set_xticks(range(SOM.N_ACTIONS), SOM.ACTIONS, rotation=45)
    ax.set_yticks(range(SOM.N_ACTIONS), SOM.ACTIONS)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    for i in range(SOM.N_ACTIONS):
        for j in range(SOM.N_ACTIONS):
            if cm[i, j] >= 0.01:
                ax.text(
                    j,
                    i,
                    f"{cm[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="white" if cm[i, j] > 0.5 else "black",
                )
    fig.colorbar(im)
    fig.tight_layout()
    fig.savefig(os.path.join(workdir, "confusion.png"), dpi=120)
    plt.close(fig)
    cmap = ListedColormap(plt.get_cmap("tab10").colors[: SOM.N_ACTIONS])
    fig, axes = plt.subplots(len(ribbons), 1, figsize=(8, 0.6 * len(ribbons) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    gt = ribbons[0][1]
    bounds = np.flatnonzero(np.diff(SOM.PHASE_OF_ACTION[gt])) + 0.5
    for ax, (name, seq) in zip(axes, ribbons):
        ax.imshow(
            seq[None],
            aspect="auto",
            cmap=cmap,
            vmin=-0.5,
            vmax=SOM.N_ACTIONS - 0.5,
            interpolation="nearest",
        )
        for b in bounds:
            ax.axvline(b, color="k", ls="--", lw=1)
        ax.set_yticks([0], [name])
    axes[-1].set_xlabel("frame (10 Hz)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(i)) for i in range(SOM.N_ACTIONS)]
    fig.legend(handles, SOM.ACTIONS, ncol=8, loc="upper center", fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    fig.savefig(os.path.join(workdir, "ribbons.png"), dpi=120)
    plt.close(fig)

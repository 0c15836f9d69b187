"""A small synthetic SPARTAN dataset written with the real dataset format.

For tests and throughput runs that must not wait for MJX rollouts: episodes
have the stored fields of ``jspartan generate`` (10 Hz states and labels) with
labels that are a function of the states (rings move to a phase-specific
place, the left arm reaches, grasps and releases), so a network can learn
them. Not a substitute for the simulator in results.
"""

from __future__ import annotations

import numpy as np

from jspartan.data import dataset as D
from sims import vocab

FPS = 10.0


def synthetic_episode(rng: np.random.Generator, n_frames: int, user: int) -> dict:
    """One episode of ``n_frames`` 10 Hz frames (fields as in ``sims.spartan_task``)."""
    cuts = np.sort(rng.choice(np.arange(1, n_frames), size=5, replace=False))
    phase = np.searchsorted(cuts, np.arange(n_frames), side="right").astype(np.int8)
    anchor = np.array(
        [[-0.04, 0.04], [0.04, 0.04], [-0.04, -0.04], [0.04, -0.04], [0.0, 0.0], [0.0, 0.08]]
    )
    ring_pos = np.zeros((n_frames, 4, 3), np.float32)
    for r in range(4):
        ring_pos[:, r, :2] = anchor[phase] + 0.012 * np.array([np.cos(r * 1.57), np.sin(r * 1.57)])
    ring_pos[:, :, 2] = 0.002
    ring_pos += rng.normal(0, 0.001, ring_pos.shape).astype(np.float32)
    ring_quat = np.zeros((n_frames, 4, 4), np.float32)
    ring_quat[..., 0] = 1.0
    t = np.arange(n_frames) / FPS
    tip = np.zeros((n_frames, 2, 4), np.float32)
    tip[:, 0, :2] = anchor[phase] + 0.01 * np.stack([np.sin(t), np.cos(t)], -1)
    tip[:, 1, :2] = np.array([0.06, -0.02])
    tip[:, :, 2] = 0.03
    cyc = (np.arange(n_frames) // 5) % 3  # reach, grasp, release in 0.5 s steps
    verb = np.full((n_frames, 2), vocab.NULL_VERB, np.int8)
    target = np.full((n_frames, 2), vocab.NULL_TARGET, np.int8)
    verb[:, 0] = cyc
    ring = vocab.T_RING["red"] + (phase % 4)
    target[:, 0] = np.where(cyc == 2, vocab.T_PEG["green"], ring)
    tip[:, 0, 2] -= 0.02 * (cyc == 1)
    grip = np.where(cyc[:, None] == 1, 0.0, 1.0) * np.ones((1, 2))
    return {
        "ring_pos": ring_pos,
        "ring_quat": ring_quat,
        "tip": tip,
        "tip_vel": np.gradient(tip, axis=0).astype(np.float32) * FPS,
        "grip": grip.astype(np.float32),
        "held": np.full((n_frames, 2), -1, np.int8),
        "phase": phase,
        "verb": verb,
        "target": target,
        "mode": np.ones((n_frames, 2), np.int8),
        "user": np.int32(user),
        "complete": np.bool_(True),
    }


def write_synthetic_dataset(
    root: str, n_episodes: int = 6, n_frames: int = 120, users: int = 3, seed: int = 0
) -> dict:
    """Writes ``n_episodes`` synthetic episodes and a manifest to ``root``; returns the manifest."""
    rng = np.random.default_rng(seed)
    entries = []
    for i in range(n_episodes):
        ep = synthetic_episode(rng, n_frames + int(rng.integers(0, 20)), i % users)
        sha = D.write_episode(root, i, ep)
        entries.append(
            {
                "index": i,
                "file": D.episode_name(i),
                "sha256": sha,
                "user": i % users,
                "frames": len(ep["phase"]),
                "complete": True,
            }
        )
    manifest = {
        "format": D.FORMAT_VERSION,
        "task": "spartan",
        "seed": seed,
        "config": {"synthetic": True, "episodes": n_episodes, "frames": n_frames, "seed": seed},
        "fps": FPS,
        "label_hz": 1.0,
        "vocab": vocab.as_dict(),
        "episodes": entries,
    }
    D.write_manifest(root, manifest)
    return manifest

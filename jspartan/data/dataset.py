"""Datasets on disk: one compressed ``.npz`` per episode plus ``manifest.json``.

Layout of ``DIR``::

    manifest.json          config, seed, package versions, per-episode checksums
    episodes/ep_00000.npz  arrays over frames (axis 0), see EPISODE_FIELDS

Episodes are written atomically (temporary file, fsync, rename), and the
manifest is rewritten atomically after each chunk, so a run killed at any
moment leaves only complete episodes; re-running the same command skips the
episodes whose file matches its checksum. A directory holding a dataset of
another config is refused, never overwritten.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import tempfile
from importlib import metadata

import numpy as np

from jspartan.errors import UserError

MANIFEST = "manifest.json"
FORMAT_VERSION = 1
EPISODE_FIELDS = (
    "ring_pos",
    "ring_quat",
    "tip",
    "tip_vel",
    "grip",
    "held",
    "phase",
    "verb",
    "target",
    "mode",
)


def episode_name(i: int) -> str:
    return f"episodes/ep_{i:05d}.npz"


def sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write_bytes(path: str, data: bytes) -> None:
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".", prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_episode(root: str, index: int, arrays: dict) -> str:
    """Writes one episode atomically; returns its sha256."""
    buf = io.BytesIO()
    # Fixed member order and no timestamps inside: same arrays -> same bytes.
    np.savez_compressed(buf, **{k: np.array(arrays[k], order="C") for k in sorted(arrays)})
    data = buf.getvalue()
    atomic_write_bytes(os.path.join(root, episode_name(index)), data)
    return hashlib.sha256(data).hexdigest()


def read_episode(root: str, index: int) -> dict:
    with np.load(os.path.join(root, episode_name(index))) as z:
        return {k: z[k] for k in z.files}


def package_versions() -> dict:
    out = {"python": platform.python_version()}
    for p in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "numpy", "jspartan"):
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out


def read_manifest(root: str) -> dict | None:
    path = os.path.join(root, MANIFEST)
    if not os.path.exists(path):
        return None
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise UserError(
            f"{path} is not valid JSON ({e}): move the directory away or delete it"
        ) from e


def write_manifest(root: str, manifest: dict) -> None:
    atomic_write_bytes(
        os.path.join(root, MANIFEST), json.dumps(manifest, indent=1, sort_keys=True).encode()
    )


def open_dataset(root: str) -> dict:
    """Checks that ``root`` holds a complete dataset and returns its manifest."""
    m = read_manifest(root)
    if m is None:
        raise UserError(
            f"no dataset at '{root}' (no {MANIFEST}): make one with `jspartan generate --out {root}`"
        )
    missing = [
        e["index"] for e in m["episodes"] if not os.path.exists(os.path.join(root, e["file"]))
    ]
    if missing:
        raise UserError(
            f"dataset '{root}' lacks episodes {missing[:5]}: re-run its `jspartan generate` command to finish it"
        )
    return m


def finished_episodes(root: str, manifest: dict | None) -> set[int]:
    """Episodes already on disk whose bytes match the manifest's checksum."""
    if manifest is None:
        return set()
    done = set()
    for e in manifest.get("episodes", []):
        path = os.path.join(root, e["file"])
        if os.path.exists(path) and sha256_file(path) == e["sha256"]:
            done.add(e["index"])
    return done

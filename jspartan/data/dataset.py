"""Datasets on disk: one compressed ``.npz`` per episode plus ``manifest.json``.

Layout of ``DIR``::

    manifest.json          config, seed, package versions, per-episode checksums
    episodes/ep_00000.npz  arrays over frames (axis 0), see EPISODE_FIELDS

Every file is written atomically (temporary file, fsync, rename, mode 0644).
The generator writes the manifest before its first episode and rewrites it after
each finished one, so a run killed at any moment leaves a manifest listing only
complete episodes; re-running the same command skips the episodes whose file
matches its checksum. A directory holding a dataset of another config is
refused, never overwritten.

Readers (:func:`open_dataset`) check every episode file against the manifest's
checksum and name the first that differs; ``verify=False`` (the CLI's
``--no-verify``) skips that for speed. A file that is not an episode archive
(truncated, foreign) is reported by name by :func:`read_episode`.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import zipfile
import zlib
from importlib import metadata

import numpy as np

from common.errors import UserError
from jspartan.files import atomic_write_bytes

__all__ = [
    "EPISODE_FIELDS",
    "FORMAT_VERSION",
    "MANIFEST",
    "episode_name",
    "finished_episodes",
    "open_dataset",
    "read_episode",
    "read_manifest",
    "set_verify_default",
    "sha256_file",
    "write_episode",
    "write_manifest",
]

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


def write_episode(root: str, index: int, arrays: dict) -> str:
    """Writes one episode atomically; returns its sha256."""
    buf = io.BytesIO()
    # Fixed member order and no timestamps inside: same arrays -> same bytes.
    np.savez_compressed(buf, **{k: np.array(arrays[k], order="C") for k in sorted(arrays)})
    data = buf.getvalue()
    atomic_write_bytes(os.path.join(root, episode_name(index)), data)
    return hashlib.sha256(data).hexdigest()


def read_episode(root: str, index: int) -> dict:
    """The arrays of episode ``index``; a missing or unreadable file is a UserError naming it."""
    path = os.path.join(root, episode_name(index))
    if not os.path.isfile(path):
        raise UserError(
            f"episode file '{path}' is missing: re-run the dataset's `jspartan generate` command"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        raise UserError(
            f"episode file '{path}' is not a readable episode archive ({type(e).__name__}): "
            "re-run the dataset's `jspartan generate` command to rewrite it"
        ) from e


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
    if os.path.isdir(path):
        raise UserError(f"{path} is a folder, not a manifest: move the directory away")
    try:
        with open(path, encoding="utf-8") as f:
            m = json.load(f)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(
            f"{path} is not valid JSON ({str(e).splitlines()[0]}): move the directory away or delete it"
        ) from e
    _check_manifest(path, m)
    return m


def _is_entry(e) -> bool:
    return (
        isinstance(e, dict)
        and isinstance(e.get("index"), int)
        and isinstance(e.get("sha256"), str)
        and e.get("file") == episode_name(e["index"])
    )


def _check_manifest(path: str, m) -> None:
    """The manifest's shape: an object with an episode list of index, file and sha256."""
    episodes = m.get("episodes") if isinstance(m, dict) else None
    if not isinstance(episodes, list) or not all(_is_entry(e) for e in episodes):
        raise UserError(
            f"{path} is not a jspartan manifest (no episode list of index, file, sha256): "
            "move the directory away or delete it"
        )


def write_manifest(root: str, manifest: dict) -> None:
    """Writes ``manifest`` atomically (left untouched when it already holds these bytes)."""
    path = os.path.join(root, MANIFEST)
    data = json.dumps(manifest, indent=1, sort_keys=True).encode()
    if os.path.isfile(path):
        with open(path, "rb") as f:
            if f.read() == data:
                return
    atomic_write_bytes(path, data)


_VERIFY = {"default": True}


def set_verify_default(verify: bool) -> None:
    """Whether :func:`open_dataset` checks checksums when not told (the CLI's ``--no-verify``)."""
    _VERIFY["default"] = bool(verify)


def open_dataset(root: str, verify: bool | None = None) -> dict:
    """Checks that ``root`` holds a complete, intact dataset and returns its manifest.

    ``verify`` (default: True, or as set by :func:`set_verify_default`): every episode
    file must match the manifest's sha256; the first that does not is named.
    """
    if os.path.exists(root) and not os.path.isdir(root):
        raise UserError(f"dataset '{root}' is a file: pass the dataset folder")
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
    config = m.get("config")
    want = config.get("episodes") if isinstance(config, dict) else None
    if isinstance(want, int) and len(m["episodes"]) < want:
        raise UserError(
            f"dataset '{root}' is incomplete ({len(m['episodes'])} of {want} episodes): re-run "
            "its `jspartan generate` command to finish it"
        )
    if _VERIFY["default"] if verify is None else verify:
        _verify_checksums(root, m)
    return m


def _verify_checksums(root: str, manifest: dict) -> None:
    for e in manifest["episodes"]:
        path = os.path.join(root, e["file"])
        if sha256_file(path) != e["sha256"]:
            raise UserError(
                f"episode file '{path}' does not match the manifest's checksum (edited, swapped "
                "or damaged): re-run the dataset's `jspartan generate` command, or pass "
                "--no-verify to use it anyway"
            )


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

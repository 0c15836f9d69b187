"""Writing outputs safely: atomic files and the checks made before anything is written.

Every output file is written under a temporary name in its own folder and renamed
when complete, so a reader (or a resumed run) never sees half a file; finished
files are readable by the group (mode 0644). The ``check_*`` functions are the
output side of each command's validation: a command runs them all before it
writes or computes anything, so a refused command leaves the disk as it was.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator

from common.errors import UserError

TMP_PREFIX = ".tmp-"
FILE_MODE = 0o644


@contextlib.contextmanager
def atomic_path(path: str) -> Iterator[str]:
    """Yields a temporary path next to ``path`` (same extension) and renames it on success.

    For writers that take a file name (``savefig``, ``imageio``, ``np.savez``); on an
    exception the temporary file is removed and ``path`` is left as it was.
    """
    folder = os.path.dirname(path) or "."
    os.makedirs(folder, exist_ok=True)
    suffix = os.path.splitext(path)[1]
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=TMP_PREFIX, suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def remove_stale_temporaries(folder: str) -> None:
    """Deletes the temporary files a killed writer left in ``folder`` (not recursive)."""
    if not os.path.isdir(folder):
        return
    for name in os.listdir(folder):
        if name.startswith(TMP_PREFIX):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(os.path.join(folder, name))


def _nearest_existing(path: str) -> str:
    path = os.path.abspath(path)
    while not os.path.exists(path):
        path = os.path.dirname(path)
    return path


def check_output_dir(path: str, option: str) -> None:
    """``path`` is a folder or can be created as one, and is writable."""
    if not path:
        raise UserError(f"{option} is empty: pass a folder")
    if os.path.exists(path) and not os.path.isdir(path):
        raise UserError(f"{option} '{path}' is a file: choose a folder")
    base = _nearest_existing(path)
    if not os.path.isdir(base):
        raise UserError(f"{option} '{path}': '{base}' is a file, not a folder: choose another path")
    if not os.access(base, os.W_OK | os.X_OK):
        raise UserError(f"{option} '{path}': '{base}' is not writable: choose a writable folder")


def check_output_file(path: str, option: str, overwrite: bool) -> None:
    """``path`` can be written: its folder is writable, and it is new unless ``overwrite``."""
    if not path:
        raise UserError(f"{option} is empty: pass a file name")
    if os.path.isdir(path):
        raise UserError(f"{option} '{path}' is a folder: pass a file name")
    if os.path.exists(path) and not overwrite:
        raise UserError(f"{option} '{path}' exists: choose another name or pass --overwrite")
    check_output_dir(os.path.dirname(path) or ".", option)


def check_new_files(folder: str, names: list[str], option: str, overwrite: bool) -> None:
    """None of ``names`` exists in ``folder`` (unless ``overwrite``); the folder is writable."""
    check_output_dir(folder, option)
    taken = [n for n in names if os.path.exists(os.path.join(folder, n))]
    if taken and not overwrite:
        raise UserError(
            f"{option} '{folder}' already holds {', '.join(taken)}: choose another folder "
            "or pass --overwrite"
        )


def check_input_file(path: str, option: str) -> None:
    """``path`` is an existing, readable file."""
    if not os.path.exists(path):
        raise UserError(f"{option} '{path}' not found: check the path")
    if os.path.isdir(path):
        raise UserError(f"{option} '{path}' is a folder: pass a file")
    if not os.access(path, os.R_OK):
        raise UserError(f"{option} '{path}' is not readable: fix its permissions")


def check_input_dir(path: str, option: str) -> None:
    """``path`` is an existing folder."""
    if not os.path.exists(path):
        raise UserError(f"{option} '{path}' not found: check the path")
    if not os.path.isdir(path):
        raise UserError(f"{option} '{path}' is a file: pass a folder")

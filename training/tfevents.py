"""TensorBoard event files of scalar summaries, written without TensorFlow or PyTorch.

Why our own writer: tensorboardX's writer imports torch when it is installed, and torch
imported after a CUDA JAX backend can end the process (a oneMKL load failure, no
traceback). A scalar log needs two protobuf messages and a record framing, both small and
stable, so this module writes them by hand.

Format (TensorFlow's ``tensorflow/core/lib/io/record_writer.cc`` and
``tensorflow/core/util/event.proto``):

* the file is a sequence of records, each ``uint64 length`` (little-endian),
  ``uint32 masked_crc32c(length bytes)``, ``data``, ``uint32 masked_crc32c(data)``, where
  ``masked(c) = ((c >> 15 | c << 17) + 0xA282EAD8) mod 2**32`` and crc32c is the Castagnoli
  CRC (``crc32c(b"123456789") == 0xE3069283``);
* each record's data is an ``Event``: ``wall_time`` (field 1, double), ``step`` (2, int64),
  then one of ``file_version`` (3, string, ``"brain.Event:2"`` in the first record),
  ``summary`` (5, ``Summary``) or ``session_log`` (6, ``SessionLog``);
* ``Summary`` holds repeated ``value`` (field 1), each a ``Summary.Value`` with ``tag``
  (1, string) and ``simple_value`` (2, float);
* ``SessionLog`` ``status`` (1, enum) ``START = 1``: TensorBoard drops the events of a
  run at or past that event's step (how a resumed run hides what a killed one logged
  after its last checkpoint).
"""

from __future__ import annotations

import os
import socket
import struct
import time

_CRC_TABLE = []
for _n in range(256):
    _c = _n
    for _ in range(8):
        _c = (_c >> 1) ^ 0x82F63B78 if _c & 1 else _c >> 1
    _CRC_TABLE.append(_c)
del _n, _c

FILE_VERSION = "brain.Event:2"
SESSION_START = 1


def crc32c(data: bytes) -> int:
    """Castagnoli CRC-32 (reflected polynomial 0x82F63B78) of ``data``."""
    c = 0xFFFFFFFF
    table = _CRC_TABLE
    for b in data:
        c = table[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    """The record framing's masked CRC of ``data``."""
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(n: int) -> bytes:
    n &= 0xFFFFFFFFFFFFFFFF  # negative int64: two's complement, 10 bytes
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _key(field: int, wire: int) -> bytes:
    return _varint(field << 3 | wire)


def _bytes_field(field: int, payload: bytes) -> bytes:
    return _key(field, 2) + _varint(len(payload)) + payload


def scalar_summary(values: dict[str, float]) -> bytes:
    """A ``Summary`` message with one ``simple_value`` per tag."""
    out = b""
    for tag, v in values.items():
        value = _bytes_field(1, tag.encode()) + _key(2, 5) + struct.pack("<f", float(v))
        out += _bytes_field(1, value)
    return out


def event(
    step: int,
    wall_time: float,
    *,
    summary: bytes | None = None,
    file_version: str | None = None,
    session_status: int | None = None,
) -> bytes:
    """An ``Event`` message with one of a summary, a file version or a session log."""
    out = _key(1, 1) + struct.pack("<d", wall_time) + _key(2, 0) + _varint(int(step))
    if file_version is not None:
        out += _bytes_field(3, file_version.encode())
    if summary is not None:
        out += _bytes_field(5, summary)
    if session_status is not None:
        out += _bytes_field(6, _key(1, 0) + _varint(session_status))
    return out


def record(data: bytes) -> bytes:
    """``data`` framed as one record of an event file."""
    n = struct.pack("<Q", len(data))
    return n + struct.pack("<I", masked_crc32c(n)) + data + struct.pack("<I", masked_crc32c(data))


class EventWriter:
    """Appends scalar events to a new ``events.out.tfevents.*`` file in ``logdir``.

    ``purge_step``: when given, a ``SessionLog START`` at that step follows the file
    version, so TensorBoard drops the events an earlier run logged at or past it.
    Every record is flushed when written: a killed run keeps what it logged.
    """

    def __init__(self, logdir: str, purge_step: int | None = None):
        os.makedirs(logdir, exist_ok=True)
        name = f"events.out.tfevents.{int(time.time()):010d}.{socket.gethostname()}.{os.getpid()}"
        path = os.path.join(logdir, name)
        suffix = 0
        while os.path.exists(path + (f".{suffix}" if suffix else "")):
            suffix += 1
        self.path = path + (f".{suffix}" if suffix else "")
        self._f = open(self.path, "ab")
        self._write(event(0, time.time(), file_version=FILE_VERSION))
        if purge_step is not None:
            self._write(event(purge_step, time.time(), session_status=SESSION_START))

    def _write(self, data: bytes) -> None:
        self._f.write(record(data))
        self._f.flush()

    def add_scalars(self, step: int, values: dict[str, float]) -> None:
        """One event at ``step`` holding every ``{tag: value}`` of ``values``."""
        self._write(event(step, time.time(), summary=scalar_summary(values)))

    def close(self) -> None:
        self._f.close()

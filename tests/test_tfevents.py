"""TensorBoard event files written by ``training.tfevents`` (no TensorFlow, no PyTorch).

Compared against: the crc32c check value of the Castagnoli CRC (``b"123456789"`` ->
0xE3069283, RFC 3720 B.4) and two more from RFC 3720's test patterns; a small reader
written here from the record format (lengths, masked CRCs, protobuf fields); and, where
``tensorboard`` is installed (the dev extra), TensorBoard's own event loader.
"""

import glob
import os
import struct

import pytest

from training import tfevents as TF
from training.logs import MetricLogger


def test_crc32c_check_values():
    assert TF.crc32c(b"123456789") == 0xE3069283
    assert TF.crc32c(bytes(32)) == 0x8A9136AA  # RFC 3720 B.4: 32 bytes of zeros
    assert TF.crc32c(b"\xff" * 32) == 0x62A8AB43  # 32 bytes of ones
    c = TF.crc32c(b"123456789")
    assert TF.masked_crc32c(b"123456789") == (((c >> 15) | (c << 17)) + 0xA282EAD8) % 2**32


def _varint(buf, i):
    n = shift = 0
    while True:
        b = buf[i]
        i += 1
        n |= (b & 0x7F) << shift
        shift += 7
        if b < 0x80:
            return n, i


def _fields(buf):
    """(field, wire type, value) of a protobuf message: ints, doubles, floats, bytes."""
    i, out = 0, []
    while i < len(buf):
        key, i = _varint(buf, i)
        f, w = key >> 3, key & 7
        if w == 0:
            v, i = _varint(buf, i)
        elif w == 1:
            v, i = struct.unpack("<d", buf[i : i + 8])[0], i + 8
        elif w == 5:
            v, i = struct.unpack("<f", buf[i : i + 4])[0], i + 4
        elif w == 2:
            n, i = _varint(buf, i)
            v, i = buf[i : i + n], i + n
        else:
            raise AssertionError(f"wire type {w}")
        out.append((f, w, v))
    return out


def read_events(path):
    """Every record of ``path`` with both CRCs checked, decoded to dicts."""
    data = open(path, "rb").read()
    i, events = 0, []
    while i < len(data):
        head = data[i : i + 8]
        (n,) = struct.unpack("<Q", head)
        assert struct.unpack("<I", data[i + 8 : i + 12])[0] == TF.masked_crc32c(head)
        body = data[i + 12 : i + 12 + n]
        assert struct.unpack("<I", data[i + 12 + n : i + 16 + n])[0] == TF.masked_crc32c(body)
        i += 16 + n
        ev = {"values": {}}
        for f, _, v in _fields(body):
            if f == 1:
                ev["wall_time"] = v
            elif f == 2:
                ev["step"] = v
            elif f == 3:
                ev["file_version"] = v.decode()
            elif f == 5:
                for _, _, value in _fields(v):
                    kv = {g: x for g, _, x in _fields(value)}
                    ev["values"][kv[1].decode()] = kv[2]
            elif f == 6:
                ev["session_status"] = dict((g, x) for g, _, x in _fields(v))[1]
        events.append(ev)
    return events


def test_metric_logger_writes_readable_scalar_events(tmp_path):
    log = MetricLogger(str(tmp_path))
    for step in (1, 2, 3):
        log.write(step, {"loss": 1.0 / step, "lr": 1e-4})
    log.close()
    (path,) = glob.glob(str(tmp_path / "tb" / "events.out.tfevents.*"))
    ev = read_events(path)
    assert ev[0]["file_version"] == "brain.Event:2" and ev[0]["step"] == 0
    assert [e["step"] for e in ev[1:]] == [1, 2, 3]
    assert [e["values"]["loss"] for e in ev[1:]] == pytest.approx([1.0, 0.5, 1 / 3], rel=1e-6)
    assert all(e["values"]["lr"] == pytest.approx(1e-4) for e in ev[1:])


def test_a_resumed_logger_purges_past_its_step(tmp_path):
    MetricLogger(str(tmp_path)).close()
    log = MetricLogger(str(tmp_path), resume_step=40)
    log.write(41, {"loss": 0.25})
    log.close()
    paths = sorted(glob.glob(str(tmp_path / "tb" / "events.out.tfevents.*")))
    assert len(paths) == 2  # a second file, not an overwrite
    ev = read_events(max(paths, key=os.path.getsize))
    assert ev[1]["session_status"] == TF.SESSION_START and ev[1]["step"] == 41
    assert ev[2]["values"] == {"loss": 0.25}


def test_tensorboards_own_loader_reads_the_file(tmp_path):
    loader = pytest.importorskip("tensorboard.backend.event_processing.event_file_loader")
    log = MetricLogger(str(tmp_path))
    log.write(7, {"phase_acc": 0.75, "neg": -2.5})
    log.close()
    (path,) = glob.glob(str(tmp_path / "tb" / "events.out.tfevents.*"))
    events = list(loader.LegacyEventFileLoader(path).Load())
    assert events[0].file_version == "brain.Event:2"
    got = {v.tag: v.simple_value for v in events[1].summary.value}
    assert events[1].step == 7 and got == {"phase_acc": 0.75, "neg": -2.5}

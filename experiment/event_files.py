"""TensorBoard event files written and read in plain Python, so that a tabular run never imports TensorFlow.

With TensorFlow's writer, `train.py --agent q-learning --env RobotMaze-v0` took 8.3-9.5 s, 4.1 s of it
importing TensorFlow; with this one it takes 2.0 s (README, "What a run folder holds", 2026-12-24).

An event file is a TFRecord file of `Event` protocol buffers (tensorflow/core/util/event.proto). A record is
its length (uint64, little-endian), a masked CRC-32C of those 8 bytes, the bytes, and a masked CRC-32C of
them. The first Event of a file names its version. Each later one holds wall_time (field 1), step (2)
and a Summary (5) of Values. A Value has a tag (1), metadata (9) naming TensorBoard's "scalars" plugin,
and a float32 scalar TensorProto (8): byte for byte the Events `tf.summary.write` makes. Only these few fields
are encoded, so a few lines here stand in for the protobuf classes, which ship inside TensorFlow.
"""

from __future__ import annotations

import itertools
import math
import os
import socket
import struct
import time
from pathlib import Path

from agents import saving

FILE_VERSION = b"brain.Event:2"
_writers = itertools.count()


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1  # Castagnoli's polynomial, reflected
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), the checksum of TFRecord framing."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _CRC_TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc(data: bytes) -> int:
    """TFRecord's masked CRC: rotated and offset, so a checksum of data that holds checksums stays strong."""
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


# ---- protocol buffer fields ------------------------------------------------------------------------------


def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # an int64 below 0 is its two's complement
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _message_field(number: int, payload: bytes) -> bytes:
    """A length-delimited field (wire type 2): a string, bytes or an embedded message."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


# SummaryMetadata { plugin_data { plugin_name: "scalars" } }
_SCALARS_METADATA = _message_field(1, _message_field(1, b"scalars"))
_FLOAT_SCALAR = _varint(1 << 3) + _varint(1) + _message_field(2, b"")  # TensorProto: DT_FLOAT, shape ()


def _event(wall_time: float, step: int, body: bytes) -> bytes:
    """Fields in number order, a step of 0 left out: as protobuf serialises an Event."""
    if not -(2**63) <= step < 2**63:
        raise ValueError(f"a TensorBoard step must fit in int64, got {step}")
    step_field = _varint(2 << 3) + _varint(step) if step else b""
    return _varint(1 << 3 | 1) + struct.pack("<d", wall_time) + step_field + body


def _float32(value: float) -> bytes:
    try:
        return struct.pack("<f", value)
    except OverflowError:  # finite, but beyond float32: infinity, as a float32 tensor of it would be
        return struct.pack("<f", math.copysign(math.inf, value))


def scalars_event(wall_time: float, step: int, values: dict[str, float]) -> bytes:
    """One Event with a Summary holding each value as a float32 scalar under its tag."""
    summary = b"".join(
        _message_field(
            1,
            _message_field(1, tag.encode())
            + _message_field(8, _FLOAT_SCALAR + _message_field(4, _float32(value)))
            + _message_field(9, _SCALARS_METADATA),
        )
        for tag, value in values.items()
    )
    return _event(wall_time, step, _message_field(5, summary))


def _read_varint(data: bytes, i: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        byte = data[i]
        value |= (byte & 0x7F) << shift
        i += 1
        if byte < 0x80:
            return value, i
        shift += 7


def summary_step(event: bytes) -> int | None:
    """The step of an Event that holds a Summary, or None (the file-version record, a graph, ...)."""
    i, step, summary = 0, 0, False
    while i < len(event):
        key, i = _read_varint(event, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _read_varint(event, i)
            if number == 2:
                step = value - (1 << 64) if value >> 63 else value
        elif wire == 2:
            length, i = _read_varint(event, i)
            i += length
            summary = summary or number == 5
        elif wire in (1, 5):
            i += 8 if wire == 1 else 4
        else:
            raise ValueError(f"not an Event record: wire type {wire}")
    return step if summary else None


# ---- TFRecord files --------------------------------------------------------------------------------------


def record_bytes(data: bytes) -> bytes:
    """`data` framed as one TFRecord."""
    header = struct.pack("<Q", len(data))
    return header + struct.pack("<I", masked_crc(header)) + data + struct.pack("<I", masked_crc(data))


def read_records(path: Path) -> tuple[list[bytes], bool]:
    """The whole records of a TFRecord file, and whether the file ends with one (not with a torn tail)."""
    data = path.read_bytes()
    records: list[bytes] = []
    i = 0
    while i < len(data):
        header = data[i : i + 8]
        if len(header) < 8 or data[i + 8 : i + 12] != struct.pack("<I", masked_crc(header)):
            return records, False
        end = i + 12 + struct.unpack("<Q", header)[0] + 4
        if end > len(data):
            return records, False
        body = data[i + 12 : end - 4]
        if data[end - 4 : end] != struct.pack("<I", masked_crc(body)):
            return records, False
        records.append(body)
        i = end
    return records, True


class EventWriter:
    """A new event file in `logdir`, named as TensorFlow names its own, appended to and flushed per write."""

    def __init__(self, logdir: Path) -> None:
        logdir.mkdir(parents=True, exist_ok=True)
        now = time.time()
        name = f"events.out.tfevents.{int(now)}.{socket.gethostname()}.{os.getpid()}.{next(_writers)}.v2"
        self.path = logdir / name
        self._file = self.path.open("ab")
        self._write(_event(now, 0, _message_field(3, FILE_VERSION)))

    def _write(self, event: bytes) -> None:
        self._file.write(record_bytes(event))
        self._file.flush()  # TensorBoard shows a live run, and a kill loses at most the record being written

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """One Event of `values` at `step`; nothing for no values (TensorFlow's writer writes none)."""
        if values:
            self._write(scalars_event(time.time(), step, values))

    def close(self) -> None:
        self._file.close()


def drop_events_past(logdir: Path, step: int) -> None:
    """Resuming from a save at `step`, drop the scalars a killed run wrote after it (as metrics.csv drops
    its rows), so TensorBoard draws one curve, not the lost stretch and its replay on top of each other.

    Each event file is read whole up to any torn last record (a kill mid-write), and rewritten beside
    itself then renamed over, only if it held such steps or such a tail.
    """
    if not logdir.is_dir():
        return
    for path in sorted(logdir.glob("events.out.tfevents.*")):
        records, whole = read_records(path)
        try:
            kept = [r for r in records if (summary_step(r) or 0) <= step]
        except (ValueError, IndexError):  # a record that is not an Event: not a file of ours to rewrite
            continue
        if whole and len(kept) == len(records):
            continue
        tmp = logdir / ".rewriting.tmp"  # no "tfevents" in the name: TensorBoard never reads it
        try:
            saving.write_synced(tmp, b"".join(record_bytes(r) for r in kept))
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

"""TensorBoard event files in plain Python (experiment/event_files.py), checked against TensorFlow's own."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.event_files import (
    EventWriter,
    crc32c,
    drop_events_past,
    read_records,
    record_bytes,
    scalars_event,
    summary_step,
)

ROOT = Path(__file__).resolve().parents[1]


def test_crc32c_matches_the_standard_check_value() -> None:
    assert crc32c(b"123456789") == 0xE3069283  # the CRC-32C (Castagnoli) check value
    assert crc32c(b"") == 0


def test_tensorflow_reads_our_scalars_as_it_writes_its_own(tmp_path: Path) -> None:
    tf = pytest.importorskip("tensorflow")
    from tensorflow.core.framework import summary_pb2
    from tensorflow.core.util import event_pb2

    writer = EventWriter(tmp_path / "ours")
    writer.scalars(7, {"episode/return": -12.5, "train/epsilon": 0.25})
    writer.scalars(2**40, {"episode/return": 3.0})
    writer.close()
    events = list(tf.compat.v1.train.summary_iterator(str(writer.path)))
    assert events[0].file_version == "brain.Event:2"
    read = [(e.step, v.tag, float(tf.make_ndarray(v.tensor))) for e in events[1:] for v in e.summary.value]
    assert read == [(7, "episode/return", -12.5), (7, "train/epsilon", 0.25), (2**40, "episode/return", 3.0)]

    metadata = summary_pb2.SummaryMetadata(
        plugin_data=summary_pb2.SummaryMetadata.PluginData(plugin_name="scalars")
    )
    theirs = tf.summary.create_file_writer(str(tmp_path / "theirs"))
    # (step, our value, theirs): a finite value beyond float32 is infinity to both
    steps_and_values = [(7, -12.5, -12.5), (0, 1e39, float("inf")), (-3, float("nan"), float("nan"))]
    steps_and_values.append((2**63 - 1, 0.0, 0.0))
    with theirs.as_default():
        for step, _, value in steps_and_values:
            tf.summary.write("episode/return", value, step=step, metadata=metadata)
    theirs.close()
    (their_file,) = (tmp_path / "theirs").iterdir()
    their_records = [r.numpy() for r in tf.data.TFRecordDataset(str(their_file))]
    for record, (step, value, _) in zip(their_records[1:], steps_and_values, strict=True):
        wall_time = event_pb2.Event.FromString(record).wall_time
        assert scalars_event(wall_time, step, {"episode/return": value}) == record  # byte for byte

    # TFRecord framing both ways: we read TensorFlow's file, TensorFlow reads ours
    assert read_records(their_file) == (their_records, True)
    ours = [r.numpy() for r in tf.data.TFRecordDataset(str(writer.path))]
    assert read_records(writer.path) == (ours, True)
    assert [summary_step(r) for r in their_records] == [None, 7, 0, -3, 2**63 - 1]
    with pytest.raises(ValueError, match="int64"):
        writer.scalars(2**63, {"x": 1.0})


def test_a_torn_or_damaged_tail_keeps_the_whole_records_before_it(tmp_path: Path) -> None:
    writer = EventWriter(tmp_path)
    for step in (1, 2, 3):
        writer.scalars(step, {"x": float(step)})
    writer.close()
    whole = writer.path.read_bytes()
    records, ok = read_records(writer.path)
    assert ok and [summary_step(r) for r in records] == [None, 1, 2, 3]
    last = len(records[-1]) + 16  # a record's bytes: 8 of length, 4 + 4 of checksums and its body
    for cut in (1, 4, 5, last - 12, last - 8, last - 1):  # the last record cut in its body or framing
        writer.path.write_bytes(whole[:-cut])
        assert read_records(writer.path) == (records[:-1], False)
    damaged = bytearray(whole)
    damaged[-6] ^= 0xFF  # a flipped byte in the last body: its checksum fails
    writer.path.write_bytes(bytes(damaged))
    assert read_records(writer.path) == (records[:-1], False)

    writer.path.write_bytes(whole + b"\x40\x00\x00")  # a kill mid-header
    drop_events_past(tmp_path, 2)
    assert [summary_step(r) for r in read_records(writer.path)[0]] == [None, 1, 2]
    assert read_records(writer.path)[1] and sorted(p.name for p in tmp_path.iterdir()) == [writer.path.name]
    before = writer.path.stat().st_mtime_ns
    drop_events_past(tmp_path, 2)  # nothing past 2 and no torn tail: the file is left as it is
    assert writer.path.stat().st_mtime_ns == before
    stranger = tmp_path / "events.out.tfevents.0.other"
    stranger.write_bytes(record_bytes(b"\xff\xff\x01") + b"torn")  # framed, but not an Event
    drop_events_past(tmp_path, 0)
    assert stranger.read_bytes() == record_bytes(b"\xff\xff\x01") + b"torn"  # not ours to rewrite


def test_a_tabular_run_writes_tensorboard_without_importing_tensorflow(tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from experiment.cli import main\n"
        "code = main(sys.argv[1:])\n"
        "print(code, 'tensorflow' in sys.modules)\n"
    )
    args = ["--agent", "q-learning", "--env", "RobotMaze-v0", "--timesteps", "3000", "--eval-every", "1000"]
    proc = subprocess.run(
        [sys.executable, "-c", code, *args, "--out", str(tmp_path / "run"), "--no-progress"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "0 False"
    (events,) = (tmp_path / "run" / "tensorboard").glob("events.out.tfevents.*")
    records, whole = read_records(events)
    steps = [summary_step(r) for r in records[1:]]
    assert whole and steps == sorted(steps) and steps[-1] == 3000  # the last evaluation's scalars
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["agent"] == "q-learning"

"""Bag writer/reader round trips, and the bags opened by independent readers.

Compatibility is checked against the real third-party readers installed
here: rosbags' AnyReader and rosbag2 Reader (metadata.yaml version 9),
mcap_ros2's read_ros2_messages (decodes with the schemas we wrote) and the
mcap package's readers with CRC validation on.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from bag_support import DT_NS, TOPICS, sample_stream, write_bag

from gyro_sim.errors import BagError
from gyro_sim.recording import BagReader, BagWriter, QosProfile, load_metadata, message_definition, qos_to_yaml
from gyro_sim.recording.metadata import dump_metadata, parse_metadata

N = 300

OPTIONS = [
    dict(),
    dict(compression="none"),
    dict(compression="lz4"),
    dict(compression="zstd", crc=False),
    dict(compression="zstd", chunk_bytes=2000),  # many chunks
    dict(compression="none", chunk_bytes=1, crc=False),  # one message per chunk
]


@pytest.fixture(params=OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "defaults")
def bag(request, tmp_path):
    records = sample_stream(N)
    path = tmp_path / "run1"
    counts = write_bag(path, records, **request.param)
    return path, records, counts


def test_reader_returns_what_was_written(bag):
    path, records, counts = bag
    assert counts == {"/clock": N, "/gyro/gimbal": N, "/gyro/config": 1}
    with BagReader(path) as r:
        assert r.counts == counts
        got = [(m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in r.messages()]
        assert r.verify() == 2 * N + 1
    # File order is write order; bytes and both times come back exactly.
    assert got == records


def test_layout_is_rosbag2s(bag):
    path, _, _ = bag
    assert sorted(p.name for p in path.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    doc = yaml.safe_load((path / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    # rosbag2_storage yaml.hpp's key order (convert<BagMetadata>::encode).
    assert list(info) == [
        "version", "storage_identifier", "duration", "starting_time", "message_count",
        "topics_with_message_count", "compression_format", "compression_mode",
        "relative_file_paths", "files", "custom_data", "ros_distro",
    ]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    topic = info["topics_with_message_count"][1]
    assert list(topic["topic_metadata"]) == ["name", "type", "serialization_format", "offered_qos_profiles",
                                             "type_description_hash"]
    qos = topic["topic_metadata"]["offered_qos_profiles"][0]
    assert list(qos) == ["history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
                         "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
    assert qos["deadline"] == {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE
    # RIHS01 of sensor_msgs/msg/JointState as rosidl generated it (and rosbags computes it).
    from bag_support import TYPESTORE

    assert topic["topic_metadata"]["type_description_hash"] == TYPESTORE.hash_rihs01("sensor_msgs/msg/JointState")
    assert info["duration"]["nanoseconds"] == (N * 1_000_000 + 1000)


def test_mcap_records_as_rosbag2_storage_mcap_writes_them(bag):
    path, _, _ = bag
    from mcap.reader import make_reader

    with open(path / "run1_0.mcap", "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        gimbal = next(c for c in summary.channels.values() if c.topic == "/gyro/gimbal")
        assert set(gimbal.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert gimbal.metadata["offered_qos_profiles"].startswith(
            "- history: unknown\n  depth: 0\n  reliability: reliable")
        assert summary.statistics.message_count == 2 * N + 1
        assert sum(1 for _ in reader.iter_messages()) == 2 * N + 1
        meta = list(reader.iter_metadata())
        assert [m.name for m in meta] == ["rosbag2"]
        inner = parse_metadata("rosbag2_bagfile_information:\n"
                               + "".join("  " + line + "\n"
                                         for line in meta[0].metadata["serialized_metadata"].splitlines()))
        assert inner == load_metadata(path)


def test_rosbags_anyreader_reads_and_decodes(bag):
    path, records, _ = bag
    from rosbags.highlevel import AnyReader

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with AnyReader([path]) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
            assert counts == {"/clock": N, "/gyro/gimbal": N, "/gyro/config": 1}
            gimbals = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                       if c.topic == "/gyro/gimbal"]
    assert len(gimbals) == N
    last = gimbals[-1]
    assert last.name == ["alpha1", "alpha2"]
    assert last.header.stamp.sec * 10**9 + last.header.stamp.nanosec == N * DT_NS
    assert last.position[0] == pytest.approx(0.001 * N, abs=0)  # bytes are copied, so exactly equal


def test_rosbags_rosbag2_reader_metadata_round_trip(bag):
    path, _, _ = bag
    from rosbags.rosbag2 import Reader

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Reader(path) as reader:
            assert reader.message_count == 2 * N + 1
            conns = {c.topic: c for c in reader.connections}
            assert conns["/gyro/config"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
            assert conns["/gyro/gimbal"].digest.startswith("RIHS01_")
            assert reader.ros_distro == "jazzy"
            assert not reader.compression_mode  # chunk compression lives inside the MCAP storage
            # rosbags adds 1 ns to make the range half-open.
            assert reader.start_time == 1_700_000_000_000_000_000 and reader.duration == N * 1_000_000 + 1000 + 1


def test_mcap_ros2_decodes_with_our_schemas(bag):
    path, _, _ = bag
    from mcap_ros2.reader import read_ros2_messages

    seen = {}
    for m in read_ros2_messages(str(path / "run1_0.mcap")):
        seen[m.channel.topic] = seen.get(m.channel.topic, 0) + 1
        if m.channel.topic == "/gyro/gimbal":
            last = m.ros_msg
    assert seen == {"/clock": N, "/gyro/gimbal": N, "/gyro/config": 1}
    assert list(last.name) == ["alpha1", "alpha2"]


def test_metadata_text_round_trips():
    from gyro_sim.recording.metadata import BagInfo, FileInfo, TopicInfo

    info = BagInfo(
        duration_ns=5, starting_time_ns=7, message_count=3,
        topics=(TopicInfo("/a", "std_msgs/msg/String", "cdr", (QosProfile(history="keep_last", depth=10),),
                          "RIHS01_x", 3),
                TopicInfo("/b: odd", "std_msgs/msg/Bool", "cdr", (), "", 0)),
        relative_file_paths=("x_0.mcap",), files=(FileInfo("x_0.mcap", 7, 5, 3),),
        custom_data={"note": "two words: yes", "n": "1"},
    )
    text = dump_metadata(info)
    assert parse_metadata(text) == info
    assert '  compression_format: ""\n' in text and "  ros_distro: jazzy\n" in text
    assert "offered_qos_profiles: []" in text
    empty = BagInfo()
    assert "  custom_data: ~\n" in dump_metadata(empty)  # yaml-cpp writes an empty map as null
    assert qos_to_yaml([]) == ""


def test_message_definition_follows_rosbag2():
    """rosbag2_cpp LocalMessageDefinitionSource: root text, then sorted dependencies, depth first."""
    text = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    heads = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert heads == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    js = message_definition("sensor_msgs/msg/JointState")
    from gyro_sim.recording.msgdefs import msg_file

    assert js.startswith(msg_file("sensor_msgs/msg/JointState").read_text())
    assert "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" in js
    # rosbags parses the text into the same fields as its own JointState.
    from rosbags.typesys import get_types_from_msg

    types = get_types_from_msg(js, "sensor_msgs/msg/JointState")
    fields = [f[0] for f in types["sensor_msgs/msg/JointState"][1]]
    assert fields == ["header", "name", "position", "velocity", "effort"]


def test_chunk_closed_by_age_is_on_disk_before_finish(tmp_path, monkeypatch):
    """The writer closes a chunk once its data is ``max_chunk_age_s`` old: by the flush timer's
    ``flush_due()`` or by the next write.  Its clock is the test's (no sleeping, no race with load)."""
    from gyro_sim.recording import writer as writer_module

    now = [1000.0]
    monkeypatch.setattr(writer_module, "time", SimpleNamespace(monotonic=lambda: now[0]))
    path = tmp_path / "aged"
    records = sample_stream(3)
    w = BagWriter(path, max_chunk_age_s=0.05)
    for name, (type_name, qos) in TOPICS.items():
        w.add_topic(name, type_name, qos)
    for rec in records[:3]:
        w.write(*rec)
    now[0] += 0.049
    assert not w.flush_due()  # younger than 0.05 s
    now[0] += 0.002
    assert w.flush_due()
    # Not finished: no footer, but the salvage reader sees the flushed chunk.
    with BagReader(path / "aged_0.mcap", salvage=True) as r:
        assert [m.data for m in r.messages()] == [rec[1] for rec in records[:3]]
    with pytest.raises(BagError, match="truncated"):
        BagReader(path / "aged_0.mcap")
    w.write(*records[3])  # a new chunk, its age counted from here
    now[0] += 0.06
    w.write(*records[4])  # a write into a chunk that is already old closes it too
    with BagReader(path / "aged_0.mcap", salvage=True) as r:
        assert [m.data for m in r.messages()] == [rec[1] for rec in records[:5]]
    assert not w.flush_due()  # nothing left open
    assert w.counts["/clock"] == 2
    info = w.finish()
    assert w.finish() is info  # safe twice
    assert info.message_count == 5


def test_refusals(tmp_path):
    existing = tmp_path / "bag"
    existing.mkdir()
    with pytest.raises(BagError, match=r"bag exists already; a bag is never overwritten"):
        BagWriter(existing)
    with pytest.raises(BagError, match="unknown chunk compression 'bz2'"):
        BagWriter(tmp_path / "b", compression="bz2")
    w = BagWriter(tmp_path / "c")
    with pytest.raises(BagError, match="topic /nope was not added"):
        w.write("/nope", b"\0\1\0\0", 1)
    w.add_topic("/a", "std_msgs/msg/String")
    with pytest.raises(BagError, match="already recorded as std_msgs/msg/String"):
        w.add_topic("/a", "std_msgs/msg/Bool")
    with pytest.raises(BagError, match="no message definition for no_pkg/msg/X"):
        w.add_topic("/x", "no_pkg/msg/X")
    with pytest.raises(BagError, match=r"times must be integers in \[0, 2\^64\) ns"):
        w.write("/a", b"\0\1\0\0", -1)
    w.finish()
    with pytest.raises(BagError, match="is finished; no more writes"):
        w.write("/a", b"\0\1\0\0", 1)


@pytest.mark.ros
def test_write_error_keeps_what_was_written(tmp_path):
    """A full disk, for real: RLIMIT_FSIZE makes write() fail with EFBIG past 64 KiB."""
    script = f"""
import resource, signal, sys
sys.path.insert(0, {str(Path(__file__).parent)!r}); sys.path.insert(0, {str(Path(__file__).parent.parent)!r})
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536))
from bag_support import TOPICS, sample_stream
from gyro_sim.errors import BagError
from gyro_sim.recording import BagWriter
w = BagWriter({str(tmp_path / 'full')!r}, compression='none', chunk_bytes=8000)
for name, (t, q) in TOPICS.items():
    w.add_topic(name, t, q)
try:
    for rec in sample_stream(2000):
        w.write(*rec)
    print('no error')
except BagError as exc:
    print('write:', exc)
try:
    w.finish()
except BagError as exc:
    print('finish:', exc)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("write: cannot write ") and "File too large" in lines[0], out.stdout
    assert "what was written before stays readable" in lines[0]
    assert lines[1].startswith("finish: ") and "messages (gyro_record --recover" in lines[1]
    full = tmp_path / "full"
    # The tail fitted (or not); either way the complete chunks read back, in order.
    with BagReader(full / "full_0.mcap", salvage=True) as r:
        got = list(r.messages())
    expected = sample_stream(2000)
    assert 0 < len(got) < len(expected)
    assert [(m.topic, m.data) for m in got] == [(t, d) for t, d, _, _ in expected[: len(got)]]

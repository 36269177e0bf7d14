"""Recording throughput and size: gyro_sim's BagWriter against rosbags' and mcap's writers.

All writers get the same serialized sensor_msgs/JointState samples (two
joints, as the simulator publishes; serialized once by rosbags) in the same
run, one topic, log times 1 ms apart and, as rosbags writes it, publish
time = log time (one extra row with the recorder's real publish time, the
header stamp).  Printed: messages per second of
write calls + finish, and file bytes per message.

    .venv/bin/python bench/bench_recording.py [N]

Target (task brief): at least rosbags' throughput and no more bytes per
message at the default compression.  rosbags.rosbag2.Writer(version=9)
supports storage "mcap" here; its default is uncompressed, its
CompressionMode.STORAGE is zstd chunks, both measured.  mcap's own Writer
(zstd, CRCs) is the alternative this module's writer was measured against.
"""

from __future__ import annotations

import gc
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, List, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gyro_sim.recording import BagWriter  # noqa: E402

TYPE = "sensor_msgs/msg/JointState"


def samples(n: int) -> List[bytes]:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    out = []
    for i in range(n):
        sec, nsec = divmod(i * 240_000_000_000, 1_000_000_000)
        msg = T[TYPE](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=""),
            name=["alpha1", "alpha2"],
            position=np.array([1.0471975511965976 + 1e-5 * np.sin(i / 57.0), 0.3 * np.cos(i / 360.0)]),
            velocity=np.array([1e-7 * i, -2e-7 * i]),
            effort=np.array([], dtype=np.float64),
        )
        out.append(bytes(ts.serialize_cdr(msg, TYPE)))
    return out


def ours(path: Path, data: List[bytes], compression: str, stamp_as_publish_time: bool = False) -> None:
    """rosbags writes publish time = log time; so do we, unless asked for the recorder's
    header-stamp publish time (two different times per record compress a little worse)."""
    with BagWriter(path, compression=compression) as w:
        w.add_topic("/gyro/gimbal", TYPE)
        write = w.write
        t0 = 1_700_000_000_000_000_000
        for i, d in enumerate(data):
            log = t0 + i * 1_000_000
            write("/gyro/gimbal", d, log, i * 240_000_000_000 if stamp_as_publish_time else log)


def rosbags_writer(path: Path, data: List[bytes], compressed: bool) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        conn = w.add_connection("/gyro/gimbal", TYPE, typestore=ts)
        t0 = 1_700_000_000_000_000_000
        for i, d in enumerate(data):
            w.write(conn, t0 + i * 1_000_000, d)


def mcap_writer(path: Path, data: List[bytes]) -> None:
    from mcap.writer import CompressionType, Writer

    from gyro_sim.recording import message_definition

    path.mkdir()
    with open(path / f"{path.name}_0.mcap", "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start("ros2", "mcap")
        sid = w.register_schema(TYPE, "ros2msg", message_definition(TYPE).encode())
        cid = w.register_channel("/gyro/gimbal", "cdr", sid)
        t0 = 1_700_000_000_000_000_000
        for i, d in enumerate(data):
            w.add_message(cid, t0 + i * 1_000_000, d, t0 + i * 1_000_000)
        w.finish()


def measure(name: str, fn: Callable[[Path], None], n: int, repeats: int = 3) -> Tuple[str, float, float]:
    best = float("inf")
    size = 0
    for _ in range(repeats):
        root = Path(tempfile.mkdtemp())
        path = root / "bag"
        gc.collect()
        t = time.perf_counter()
        fn(path)
        best = min(best, time.perf_counter() - t)
        size = sum(p.stat().st_size for p in path.glob("*.mcap"))
        shutil.rmtree(root)
    return name, n / best, size / n


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200_000
    data = samples(n)
    print(f"{n} JointState samples of {len(data[0])} serialized bytes, one topic; best of 3 runs\n")
    rows = [
        measure("gyro_sim BagWriter, zstd chunks + CRCs (default)", lambda p: ours(p, data, "zstd"), n),
        measure("gyro_sim BagWriter, uncompressed + CRCs", lambda p: ours(p, data, "none"), n),
        measure("gyro_sim BagWriter, zstd, publish time = stamp", lambda p: ours(p, data, "zstd", True), n),
        measure("rosbags Writer v9 mcap, default (uncompressed)", lambda p: rosbags_writer(p, data, False), n),
        measure("rosbags Writer v9 mcap, zstd chunks (STORAGE)", lambda p: rosbags_writer(p, data, True), n),
        measure("mcap Writer, zstd chunks + CRCs", lambda p: mcap_writer(p, data), n),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"{'writer':<{width}}  {'messages/s':>12}  {'bytes/message':>13}")
    for name, rate, per in rows:
        print(f"{name:<{width}}  {rate:>12,.0f}  {per:>13.2f}")
    ours_rate, ours_size = rows[0][1], rows[0][2]
    ref = rows[3]
    print(f"\ndefault vs rosbags default: {ours_rate / ref[1]:.2f}x throughput, "
          f"{ours_size / ref[2]:.3f}x bytes per message")
    print(f"default vs rosbags zstd:    {ours_rate / rows[4][1]:.2f}x throughput, "
          f"{ours_size / rows[4][2]:.3f}x bytes per message")


if __name__ == "__main__":
    main()

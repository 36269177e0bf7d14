"""``gyro_import``: a rig's CSV or any driver's rosbag2 bag, written as a bag in this project's layout.

``gyro_import CSV|BAG --params FILE [--columns ...] [--units rad|deg] [--topic NAME]
[--joints A1,A2] -o DIR`` reads the source as ``gyro_monitor --csv`` / ``--bag --params``
do (:mod:`gyro_sim.rigdata`) and writes, with the project's :class:`~gyro_sim.recording.BagWriter`:

* ``/gyro/config``: the instrument's parameter set (:func:`.rig_analysis.rig_values`: the
  unknown torques at 0 and listed under ``unknown_torques``, the nominal period the data's
  median interval), once, before the samples;
* ``/gyro/gimbal``: one JointState per sample (joints ``alpha1, alpha2``, on the model's branch),
  stamped with the source's time from its first sample (``first_stamp_ns`` in the bag's
  ``custom_data`` keeps the origin);
* ``/clock``: that time, beside each sample.

``gyro_monitor --bag DIR`` then gives the answer ``gyro_monitor`` gives on the source, and
replay, Foxglove and ``gyro_plot`` take it.  A source that is a directory is a bag, else a CSV.
Bad input: one line, exit 2, and no bag directory left behind.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from gyro_sim.cli import ArgumentParser, run
from gyro_sim.errors import BagError
from gyro_sim.params import config_yaml
from gyro_sim.rigdata import Instrument, RigSeries, load_instrument, read_csv_log, read_foreign_bag
from gyro_sim.topics import CLOCK, CONFIG, GIMBAL, full_name

from .rig_analysis import rig_values

__all__ = ["main", "read_source", "write_import"]

PROG = "gyro_import"
_JOINTS = ["alpha1", "alpha2"]


def read_source(source: Path, instrument: Instrument, columns: Optional[str] = None, units: Optional[str] = None,
                topic: Optional[str] = None, joints: Optional[Sequence[str]] = None) -> RigSeries:
    """The rig's series from a CSV file or a bag directory, unwrapped for ``instrument``."""
    how = instrument.unwrapping()
    if source.is_dir():
        return read_foreign_bag(source, topic, joints, how)
    return read_csv_log(source, columns, units or "rad", how)


def write_import(series: RigSeries, instrument: Instrument, out: Path) -> Dict[str, int]:
    """The bag at ``out`` (which must not exist); returns its per-topic message counts."""
    # rosbags' CDR (a runtime dependency, as for reading foreign bags): rclpy's serialize_message
    # returns a buffer with uninitialised padding and trailing bytes, which strict readers refuse
    import numpy as np
    from rosbags.typesys import Stores, get_typestore

    from gyro_sim.recording import BagWriter, QosProfile

    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    Time, Header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
    empty = np.zeros(0, dtype=np.float64)

    values = rig_values(series, instrument)
    data_qos = [QosProfile(history="unknown", depth=0, reliability="reliable", durability="volatile")]
    latched_qos = [QosProfile(history="unknown", depth=0, reliability="reliable", durability="transient_local")]
    custom = {"gyro_import_source": series.source, "first_stamp_ns": str(int(series.stamps_ns[0]))}
    with BagWriter(out, custom_data=custom) as writer:
        # a bag holds resolved names: the import's instrument is in the root namespace
        config_topic, clock_topic, gimbal_topic = (full_name(t.name) for t in (CONFIG, CLOCK, GIMBAL))
        writer.add_topic(config_topic, CONFIG.type, latched_qos)
        writer.add_topic(clock_topic, CLOCK.type, data_qos)
        writer.add_topic(gimbal_topic, GIMBAL.type, data_qos)
        config = types[CONFIG.type](data=config_yaml(values))
        writer.write(config_topic, store.serialize_cdr(config, CONFIG.type), 0, 0)
        rel = (series.stamps_ns - series.stamps_ns[0]).tolist()
        for t_ns, a1, a2 in zip(rel, series.alpha1.tolist(), series.alpha2.tolist()):
            sec, nanosec = divmod(int(t_ns), 1_000_000_000)
            stamp = Time(sec=sec, nanosec=nanosec)
            msg = types[GIMBAL.type](header=Header(stamp=stamp, frame_id="base"), name=_JOINTS,
                                     position=np.array([a1, a2]), velocity=empty, effort=empty)
            writer.write(clock_topic, store.serialize_cdr(types[CLOCK.type](clock=stamp), CLOCK.type), t_ns, t_ns)
            writer.write(gimbal_topic, store.serialize_cdr(msg, GIMBAL.type), t_ns, t_ns)
        counts = writer.counts
    return counts


def _parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog=PROG, description="Write a rig's CSV log or any rosbag2 bag (MCAP or sqlite3) "
                            "as a bag in this project's layout (/gyro/gimbal, /gyro/config, /clock), configured "
                            "by an instrument file.")
    parser.add_argument("source", type=Path, help="a CSV file or a rosbag2 bag directory")
    parser.add_argument("--params", metavar="FILE", type=Path, required=True,
                        help="the instrument file (model, latitude_deg, base, earth_rate, the torques it knows)")
    parser.add_argument("-o", "--output", metavar="DIR", type=Path, required=True,
                        help="the bag directory to write (must not exist)")
    parser.add_argument("--columns", metavar="SPEC", help="CSV: time=COL,alpha1=[-]COL,alpha2=[-]COL")
    parser.add_argument("--units", choices=("rad", "deg"), help="CSV: angle units (default rad)")
    parser.add_argument("--topic", metavar="NAME", help="bag: the JointState topic (a full name)")
    parser.add_argument("--joints", metavar="A1,A2", help="bag: the outer and inner joint names")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = _parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    is_bag = args.source.is_dir()
    for flag, given, wants_bag in (("--columns", args.columns, False), ("--units", args.units, False),
                                   ("--topic", args.topic, True), ("--joints", args.joints, True)):
        if given is not None and wants_bag != is_bag:
            parser.error(f"{flag} is for a {'bag' if wants_bag else 'CSV'} source; {args.source} is "
                         f"{'a bag directory' if is_bag else 'not a directory (a CSV)'}")

    def body() -> int:
        if args.output.exists():
            raise BagError(f"{args.output} exists already; a bag is never overwritten, choose a new directory")
        instrument = load_instrument(args.params)
        joints: Optional[List[str]] = None if args.joints is None else [j.strip() for j in args.joints.split(",")]
        series = read_source(args.source, instrument, args.columns, args.units, args.topic, joints)
        try:
            counts = write_import(series, instrument, args.output)
        except BaseException:
            shutil.rmtree(args.output, ignore_errors=True)  # nothing half-written
            raise
        print(f"{args.output}: {counts.get(full_name(GIMBAL.name), 0)} samples from {series.source} "
              f"({series.samples_skipped} without both angles), torques unknown: "
              f"{', '.join(instrument.torques_unknown) or 'none'}")
        return 0

    run(PROG, body)


if __name__ == "__main__":
    main()

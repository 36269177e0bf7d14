"""Any driver's rosbag2 bag (MCAP or sqlite3): the two gimbal joints of its sensor_msgs/JointState.

Read through ``rosbags.highlevel.AnyReader``, which reads both storage
plugins and every rosbag2 metadata version; message types the bag does not
define come from rosbags' Jazzy type store.

* The topic: the one given (a full name); else a bag in this project's own
  layout (``gyro/gimbal``, maybe under a namespace: :data:`gyro_sim.topics.GIMBAL`)
  reads its gimbal topic, never ``gyro/gimbal_truth``; else the bag's one
  JointState topic.  Several candidates are listed in the error.
* The joints: found by name in each message, in any order, with other joints
  beside them; a message without both (or with a NaN position) is a skipped
  sample.  Missing from the whole topic, the error lists the names it has.
* The stamps: the header's (epoch time); where a header stamp is zero, the
  bag's receive time.  Sorted by stamp; a repeated stamp keeps its first
  message and counts the others as skipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_typestore

from gyro_sim.errors import BagError, RigDataError
from gyro_sim.topics import GIMBAL, GIMBAL_TRUTH, namespace_of

from .series import RigSeries
from .unwrap import Unwrapping, onto_branch

__all__ = ["JOINT_STATE", "DEFAULT_JOINTS", "choose_topic", "read_foreign_bag"]

JOINT_STATE = "sensor_msgs/msg/JointState"
#: the simulator's joint names, what a bag of this project's layout carries
DEFAULT_JOINTS = ("alpha1", "alpha2")


def choose_topic(joint_state_topics: Sequence[str], topic: Optional[str], source: str,
                 hint: str = "give one as topic") -> str:
    """The topic to read among a bag's JointState topics (see the module doc); ``hint`` ends the
    error that lists several.  ``gyro_replay`` paces a driver's bag by the same choice."""
    if topic is not None:
        if topic not in joint_state_topics:
            have = ", ".join(sorted(joint_state_topics)) or "none"
            raise RigDataError(f"{source}: no {JOINT_STATE} topic {topic!r} (its JointState topics: {have})")
        return topic
    own = [t for t in joint_state_topics if namespace_of(t, GIMBAL.name) is not None]
    if len(own) == 1:
        return own[0]
    candidates = own or [t for t in joint_state_topics if namespace_of(t, GIMBAL_TRUTH.name) is None]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise RigDataError(f"{source}: no {JOINT_STATE} topic in this bag")
    raise RigDataError(f"{source}: {len(candidates)} {JOINT_STATE} topics, {hint}: "
                       f"{', '.join(sorted(candidates))}")


def read_foreign_bag(path: Union[str, Path], topic: Optional[str] = None,
                     joints: Optional[Sequence[str]] = None, how: Unwrapping = Unwrapping()) -> RigSeries:
    """The gimbal angles of a rosbag2 bag's JointState topic, on the model's branch."""
    path = Path(path)
    names = tuple(joints) if joints else DEFAULT_JOINTS
    if len(names) != 2 or names[0] == names[1]:
        raise RigDataError(f"joints must be two different names (alpha1, alpha2), got {', '.join(names)}")
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except (AnyReaderError, OSError) as exc:
        raise BagError(f"{path}: not a bag rosbags can read: {' '.join(str(exc).split())}") from None
    try:
        topics = sorted({c.topic for c in reader.connections if c.msgtype == JOINT_STATE})
        chosen = choose_topic(topics, topic, str(path))
        conns = [c for c in reader.connections if c.topic == chosen]
        stamps, a1, a2, skipped, seen = _samples(reader, conns, names)
    except AnyReaderError as exc:
        raise BagError(f"{path}: {' '.join(str(exc).split())}") from None
    finally:
        reader.close()
    if not len(stamps) and not skipped:
        raise RigDataError(f"{path}: {chosen} has no messages")
    if not len(stamps) and not any(set(names) <= set(s) for s in seen):
        have = ", ".join(sorted({n for s in seen for n in s})) or "none"
        raise RigDataError(f"{path}: {chosen} has no joints {names[0]}, {names[1]} (its joints: {have}); "
                           f"give joints=A1,A2")
    order = np.argsort(stamps, kind="stable")
    stamps, a1, a2 = stamps[order], a1[order], a2[order]
    first = np.concatenate(([True], np.diff(stamps) > 0))  # a repeated stamp: the first message counts
    skipped += int((~first).sum())
    stamps, a1, a2 = stamps[first], a1[first], a2[first]
    alpha1, alpha2 = onto_branch(stamps.astype(np.float64) * 1e-9, a1, a2, how)
    return RigSeries(stamps_ns=stamps, alpha1=alpha1, alpha2=alpha2, samples_skipped=skipped,
                     source=f"{path} topic {chosen} joints {names[0]}, {names[1]}")


def _samples(reader: AnyReader, conns: List[Connection], names: Tuple[str, str]
             ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, int, List[Tuple[str, ...]]]:
    """Stamps (ns) and the two joints' positions of every message that has both, the count of
    those that do not, and the joint-name lists seen."""
    stamps: List[int] = []
    a1: List[float] = []
    a2: List[float] = []
    skipped = 0
    where: Dict[Tuple[str, ...], Optional[Tuple[int, int]]] = {}  # joint names -> their two indices
    for conn, received_ns, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        key = tuple(msg.name)
        if key not in where:
            where[key] = (key.index(names[0]), key.index(names[1])) if set(names) <= set(key) else None
        idx = where[key]
        if idx is None or max(idx) >= len(msg.position):
            skipped += 1
            continue
        p1, p2 = float(msg.position[idx[0]]), float(msg.position[idx[1]])
        if not (np.isfinite(p1) and np.isfinite(p2)):
            skipped += 1
            continue
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        stamps.append(stamp if stamp else received_ns)
        a1.append(p1)
        a2.append(p2)
    return (np.asarray(stamps, dtype=np.int64), np.asarray(a1, dtype=np.float64), np.asarray(a2, dtype=np.float64),
            skipped, list(where))

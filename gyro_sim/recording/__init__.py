"""Recording: rosbag2-layout MCAP bags (writer, reader, recovery) and the record/replay nodes.

The library modules (msgdefs, metadata, mcapio, writer, reader, recover)
are pure Python over ``mcap``/``zstandard``/``yaml`` and know serialized
bytes, not physics; only ``record_node`` and ``replay_node`` import rclpy.
"""

from .metadata import BagInfo, FileInfo, QosProfile, TopicInfo, load_metadata, qos_from_yaml, qos_to_yaml
from .msgdefs import has_leading_stamp, leading_stamp_ns, message_definition, type_hash
from .reader import BagMessage, BagReader, open_bag
from .recover import RecoveryReport, recover
from .writer import BagWriter, mcap_name

__all__ = [
    "BagInfo",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "FileInfo",
    "QosProfile",
    "RecoveryReport",
    "TopicInfo",
    "has_leading_stamp",
    "leading_stamp_ns",
    "load_metadata",
    "mcap_name",
    "message_definition",
    "open_bag",
    "qos_from_yaml",
    "qos_to_yaml",
    "recover",
    "type_hash",
]

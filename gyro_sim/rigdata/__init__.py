"""A rig's own data: CSV logs and other drivers' rosbag2 bags, read into gimbal angles on the model's branch.

Pure Python (no rclpy), beside the bag library: every reader returns one
:class:`RigSeries`; :mod:`.instrument` reads what the rig knows of its
gyroscope from a params file; :mod:`.unwrap` brings encoder angles onto the
model's branch.  docs/rig-data.md says what the readers accept.
"""

from .csv_log import Columns, parse_columns, read_csv_log
from .foreign_bag import read_foreign_bag
from .instrument import Instrument, instrument_from_values, load_instrument
from .live import LiveRig
from .series import RigSeries
from .simulated import simulate_log
from .unwrap import BranchTracker, Predictor, Unwrapping, free_rotation_change, onto_branch

__all__ = [
    "BranchTracker",
    "Columns",
    "Instrument",
    "LiveRig",
    "Predictor",
    "RigSeries",
    "Unwrapping",
    "free_rotation_change",
    "instrument_from_values",
    "load_instrument",
    "onto_branch",
    "parse_columns",
    "read_csv_log",
    "read_foreign_bag",
    "simulate_log",
]

"""One source per fact: the tables that the nodes, the recorder and the README share."""

from __future__ import annotations

import dataclasses

from gyro_sim import topics
from gyro_sim.model.esg import TORQUE_NAMES, EsgParams
from gyro_sim.params import SIM_PARAMS


def test_the_largest_ack_window_stays_below_the_queue_depth():
    from gyro_sim.ros.qos import DATA_QOS

    spec = next(s for s in SIM_PARAMS if s.name == "ack_window")
    assert spec.max == topics.MAX_ACK_WINDOW < topics.DATA_DEPTH == DATA_QOS.depth
    assert spec.check(topics.MAX_ACK_WINDOW) is None and spec.check(topics.MAX_ACK_WINDOW + 1) is not None


def test_every_per_sample_topic_is_data_qos_and_presubscribed():
    from gyro_sim.ros.qos import DATA_QOS, profile

    for t in topics.TOPICS:
        if t.per_sample:
            assert profile(t) == DATA_QOS and t.name in topics.PRESUBSCRIBED, t.name
    assert set(topics.PER_SAMPLE) >= {"/clock", "gyro/gimbal", "gyro/spin_axis"}
    assert len({t.name for t in topics.TOPICS}) == len(topics.TOPICS)


def test_torque_names_are_the_model_fields_and_parameters():
    fields = {f.name for f in dataclasses.fields(EsgParams)}
    names = {s.name for s in SIM_PARAMS}
    assert set(TORQUE_NAMES) <= fields and set(TORQUE_NAMES) <= names
    assert TORQUE_NAMES == ("m11", "m12", "m21", "m22", "mc1", "mc2")


def test_the_readme_topic_table_is_the_topic_table():
    from gyro_sim.app.docs import topic_table

    table = topic_table()
    for t in topics.TOPICS:
        assert f"| `{t.name}` | `{t.type}` | {', '.join(t.publishers)} | {t.qos_text} |" in table

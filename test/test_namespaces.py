"""Several instruments on one graph, without DDS: relative names, which instrument a bag holds,
replay's renaming, one /clock per graph.  The real graph, launch and processes: test_two_instruments.py."""

from __future__ import annotations

import pytest

from gyro_sim.errors import BagError
from gyro_sim.params import node_section
from gyro_sim.recording.instrument import instrument_namespace, normalise_namespace
from gyro_sim.topics import (
    CLOCK,
    DIAGNOSTICS,
    TOPICS,
    full_name,
    instrument_namespaces,
    namespace_of,
    status_name,
)


def test_every_topic_the_stack_owns_is_relative_and_clock_and_diagnostics_are_global():
    global_names = {t.name for t in TOPICS if t.name.startswith("/")}
    assert global_names == {CLOCK.name, DIAGNOSTICS.name} == {"/clock", "/diagnostics"}
    assert all(t.name.startswith("gyro/") for t in TOPICS if t.name not in global_names)


def test_names_resolve_under_a_namespace_and_back():
    assert full_name("gyro/gimbal") == "/gyro/gimbal"
    assert full_name("gyro/gimbal", "/esg1") == "/esg1/gyro/gimbal"
    assert full_name("gyro/gimbal", "/lab/esg1/") == "/lab/esg1/gyro/gimbal"
    assert full_name("/clock", "/esg1") == "/clock"
    assert namespace_of("/esg1/gyro/gimbal", "gyro/gimbal") == "/esg1"
    assert namespace_of("/gyro/gimbal", "gyro/gimbal") == "/"
    assert namespace_of("/esg1/gyro/gimbal_truth", "gyro/gimbal") is None
    assert instrument_namespaces(["/clock", "/esg2/gyro/gimbal", "/esg1/gyro/config", "/esg1/gyro/gimbal",
                                  "/diagnostics"]) == ["/esg1", "/esg2"]


def test_diagnostics_statuses_carry_the_fully_qualified_name_outside_the_root_namespace():
    assert status_name("/", "gyro_monitor") == "gyro_monitor"
    assert status_name("/esg1", "gyro_monitor") == "/esg1/gyro_monitor"


def test_a_bags_instrument_is_its_only_one_or_the_one_named():
    one = ["/clock", "/esg2/gyro/gimbal", "/esg2/gyro/config"]
    assert instrument_namespace(one, None, "bag") == "/esg2"
    assert instrument_namespace(["/gyro/gimbal"], None, "bag") == "/"
    two = one + ["/esg1/gyro/gimbal"]
    assert instrument_namespace(two, "esg1", "bag") == "/esg1"
    with pytest.raises(BagError, match=r"^bag: 2 instruments in this bag, in namespaces /esg1, /esg2: "
                                       r"give one with --namespace NS$"):
        instrument_namespace(two, None, "bag")
    with pytest.raises(BagError, match=r"no instrument in namespace /esg3 in this bag \(its instruments' "
                                       r"namespaces: /esg1, /esg2\)"):
        instrument_namespace(two, "/esg3", "bag")
    with pytest.raises(BagError, match=r"in namespaces /esg1, /esg2: play one instrument's topics with --topics$"):
        instrument_namespace(two, None, "bag", hint="play one instrument's topics with --topics")
    assert normalise_namespace("esg1/") == "/esg1" and normalise_namespace("") == "/"


def test_replay_moves_the_instruments_own_topics_and_remaps_as_ros2_bag_play():
    from gyro_sim.ros.replay_node import parse_args, played_name

    assert played_name("/esg1/gyro/gimbal", "/esg1", None, {}) == "/esg1/gyro/gimbal"
    assert played_name("/esg1/gyro/gimbal", "/esg1", "esg3", {}) == "/esg3/gyro/gimbal"
    assert played_name("/gyro/config", "/", "/esg3", {}) == "/esg3/gyro/config"
    assert played_name("/diagnostics", "/esg1", "/esg3", {}) == "/diagnostics"
    assert played_name("/esg1/gyro/gimbal", "/esg1", None, {"/esg1/gyro/gimbal": "/x"}) == "/x"
    args = parse_args(["bag", "--remap", "/gyro/gimbal:=/a/gimbal", "/clock:=/c"])
    assert args.remaps == {"/gyro/gimbal": "/a/gimbal", "/clock": "/c"}


def test_replay_refuses_a_remap_that_is_not_from_to(capsys):
    from gyro_sim.ros.replay_node import parse_args

    with pytest.raises(SystemExit) as exit_info:
        parse_args(["bag", "--remap", "gyro/gimbal=/a"])
    assert exit_info.value.code == 2
    assert "--remap 'gyro/gimbal=/a': expected FROM:=TO with absolute topic names" in capsys.readouterr().err


def test_the_scenarios_apply_in_any_namespace():
    doc = {"/**/gyro_sim": {"ros__parameters": {"m21": 0.1}}, "gyro_monitor": {"ros__parameters": {"x": 1}}}
    assert node_section(doc, "gyro_sim", "f") == {"m21": 0.1}
    assert node_section(doc, "gyro_monitor", "f") == {"x": 1}


def test_a_second_clock_publisher_is_named():
    from gyro_sim.ros.clock_check import other_clock_publishers

    assert other_clock_publishers(["/esg1/gyro_sim"], "/esg1/gyro_sim") == []
    assert other_clock_publishers(["/esg1/gyro_sim", None, "/esg2/gyro_sim"], "/esg1/gyro_sim") == ["/esg2/gyro_sim"]
    assert other_clock_publishers(["/gyro_sim", "/gyro_sim"], "/gyro_sim") == ["/gyro_sim"]


def test_gyro_monitor_refuses_namespace_without_bag(capsys):
    from gyro_sim.app.monitor import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--namespace", "esg1"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "gyro_monitor: error: --namespace needs --bag (see gyro_monitor --help)\n"


def test_gyro_replay_refuses_a_bag_of_two_instruments_without_topics(tmp_path, capsys):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from gyro_sim.recording.writer import BagWriter
    from gyro_sim.ros.replay_node import main

    bag = tmp_path / "two"
    writer = BagWriter(bag)
    for i, ns in enumerate(("/esg1", "/esg2")):
        writer.add_topic(f"{ns}/gyro/config", "std_msgs/msg/String", [])
        writer.write(f"{ns}/gyro/config", serialize_message(String(data="gyro_sim: {}")), i + 1, i + 1)
    writer.finish()
    with pytest.raises(SystemExit) as exit_info:
        main([str(bag)])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == (f"gyro_replay: error: {bag}: 2 instruments in this bag, in namespaces "
                                       "/esg1, /esg2: play one instrument's topics with --topics\n")

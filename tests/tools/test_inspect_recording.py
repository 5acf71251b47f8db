"""`reachcast inspect`: per-topic counts, rates and time range, from our writer and a real bag."""

from __future__ import annotations

from pathlib import Path

from factories import write_small_recording

from stages.tools.inspect_recording import format_report, inspect_recording

BAGS = Path(__file__).resolve().parents[1] / "data" / "external" / "ros-bags" / "rosbag.js"


def test_counts_rates_and_span_of_a_small_recording(tmp_path: Path) -> None:
    rec = tmp_path / "s.mcap"
    write_small_recording(rec)
    info = inspect_recording(rec)
    joints = info["topics"]["/joint_states"]
    assert joints["msgtype"] == "sensor_msgs/msg/JointState"
    assert joints["messages"] == 102  # 100, one exact duplicate, one late
    assert joints["rate_hz"] == 125.0
    assert info["topics"]["/camera_b/image/compressed"]["rate_hz"] == 30.0
    assert info["topics"]["/tf_static"]["rate_hz"] is None  # one message: no rate
    assert (info["start_ns"], info["end_ns"]) == (10_000_000_000, 13_000_000_000)
    assert info["problems"] == [] and not info["salvage"]["damaged"]
    text = format_report(info)
    assert "(3.000 s)" in text and text.endswith("problems: none")


def test_a_real_ros1_bag_from_another_project() -> None:
    info = inspect_recording(BAGS / "example-bz2.bag")
    assert info["topics"]["/tf"]["messages"] == 2688
    assert info["topics"]["/turtle1/pose"]["msgtype"] == "turtlesim/msg/Pose"
    assert round((info["end_ns"] - info["start_ns"]) / 1e9, 1) == 21.7
    empty = inspect_recording(BAGS / "no-messages.bag")
    assert empty["topics"] == {} and empty["start_ns"] is None

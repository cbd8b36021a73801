"""Real-robot hand-off: PoseStamped CDR decoded by pycdr2 (an independent library), over Zenoh.

No `from __future__ import annotations` here: pycdr2 reads the field types at class creation.
"""

import json
import math
import queue
from dataclasses import dataclass

import numpy as np
import pytest
from pycdr2 import IdlStruct
from pycdr2.types import float64, int32, uint32

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.core.handoff import DEFAULT_KEY, HandoffError, TcpTargetPublisher, pose_stamped_cdr


@dataclass
class Time(IdlStruct, typename="builtin_interfaces/msg/Time"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs/msg/Header"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs/msg/Point"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs/msg/Quaternion"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs/msg/Pose"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs/msg/PoseStamped"):
    header: Header
    pose: Pose


def test_cdr_is_what_an_independent_decoder_reads():
    half = math.sqrt(0.5)
    data = pose_stamped_cdr([0.1, -0.2, 0.3], [2 * half, 0, 0, 2 * half], "world", 1700000000.25)
    assert len(data) == 84 and data[:4] == b"\x00\x01\x00\x00"  # CDR little-endian header
    msg = PoseStamped.deserialize(data)
    assert msg.header.frame_id == "world"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1700000000, 250_000_000)
    assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (0.1, -0.2, 0.3)
    q = msg.pose.orientation
    assert np.allclose([q.w, q.x, q.y, q.z], [half, 0, 0, half])  # normalised, ROS order
    assert msg.serialize() == data  # byte-identical both ways

    for bad in ([math.nan, 0, 0], [0, 0]):
        with pytest.raises(HandoffError, match="position"):
            pose_stamped_cdr(bad, [1, 0, 0, 0], "world", 0.0)
    with pytest.raises(HandoffError, match="zero quaternion"):
        pose_stamped_cdr([0, 0, 0], [0, 0, 0, 0], "world", 0.0)


def test_targets_arrive_through_zenoh_in_the_robot_base_frame():
    endpoint = free_endpoint()
    robot_side = open_session(BusConfig(listen=[endpoint]))
    studio = open_session(BusConfig(mode="client", connect=[endpoint]))
    received: queue.Queue = queue.Queue()
    sub = robot_side.declare_subscriber(DEFAULT_KEY, lambda s: received.put(s))
    # robot base 1 m along world x, turned 90° about z
    yaw = [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]
    handoff = TcpTargetPublisher(
        studio, frame_id="base_link", base_from_world=([1.0, 0, 0], yaw), clock=lambda: 12.5
    )
    try:
        for _ in range(50):  # the route may take a moment after connecting
            handoff.publish([0.5, 0.0, 0.2], [1, 0, 0, 0], source="operator")
            try:
                sample = received.get(timeout=0.1)
                break
            except queue.Empty:
                continue
        else:
            raise AssertionError("no sample arrived")
        assert str(sample.key_expr) == "avstudio/robot/tcp_target"
        assert json.loads(sample.attachment.to_bytes()) == {"source": "operator"}
        msg = PoseStamped.deserialize(sample.payload.to_bytes())
        assert msg.header.frame_id == "base_link" and msg.header.stamp.sec == 12
        p, q = msg.pose.position, msg.pose.orientation
        assert np.allclose([p.x, p.y, p.z], [1.0, 0.5, 0.2])  # x → y, then the offset
        assert np.allclose([q.w, q.x, q.y, q.z], yaw)

        rot = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # the twin's tcp_pose() form
        data = TcpTargetPublisher.publish_pose_matrix(handoff, [0, 0, 0], rot)
        q = PoseStamped.deserialize(data).pose.orientation
        assert np.allclose([q.w, q.z], [math.cos(math.pi / 2), math.sin(math.pi / 2)])
        with pytest.raises(HandoffError, match="source"):
            handoff.publish([0, 0, 0], [1, 0, 0, 0], source="robot")
    finally:
        handoff.close()
        sub.undeclare()
        studio.close()
        robot_side.close()

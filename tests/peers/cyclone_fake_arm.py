#!/usr/bin/env python3
"""A fake ros2_control arm on Cyclone DDS (the `cyclonedds` Python binding), for
tests/ros2_loopback.rs: the same robot as the test's RustDDS fake, on ROS 2's wire names.

- subscribes `rt/<ns>/arm_controller/joint_trajectory` (trajectory_msgs/JointTrajectory) and
  `rt/<ns>/gripper_controller/commands` (std_msgs/Float64MultiArray);
- publishes `rt/<ns>/joint_states` (arm and fingers in separate messages, 100 Hz) and a 32x24
  16UC1 depth image with its camera info on `rt/<ns>/camera/depth` and `rt/<ns>/camera/info`
  (30 Hz); the fingers move at 0.1 m/s and stall at the object's width.

Usage: cyclone_fake_arm.py CONFIG_JSON. It prints `ready`, then one JSON line per command
received (`{"traj": ...}` or `{"grip": [...]}`); on stdin, `freeze` makes the arm ignore
trajectories other than a stop (an empty one) and `quit` (or end of input) stops it.
Run it with CYCLONEDDS_URI pinning Cyclone to the loopback interface.
"""

import json
import sys
import threading
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class JointTrajectoryPoint(
    IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"
):
    positions: sequence[float64]
    velocities: sequence[float64]
    accelerations: sequence[float64]
    effort: sequence[float64]
    time_from_start: Duration


@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header
    joint_names: sequence[str]
    points: sequence[JointTrajectoryPoint]


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str
    size: uint32
    stride: uint32


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: sequence[MultiArrayDimension]
    data_offset: uint32


@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout
    data: sequence[float64]


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest


def stamp(t):
    sec = int(t)
    return Time(sec=sec, nanosec=int((t - sec) * 1e9))


def secs(d):
    return d.sec + d.nanosec * 1e-9


class Motion:
    """Linear motion from `start` (at `t0`) through the trajectory's points."""

    def __init__(self, t0, start, points):
        self.t0, self.start, self.points = t0, start, points

    def at(self, t):
        dt = t - self.t0
        pt, pq = 0.0, self.start
        for ti, qi in self.points:
            if dt < ti:
                s = min(max((dt - pt) / (ti - pt), 0.0), 1.0)
                return [a + s * (b - a) for a, b in zip(pq, qi)]
            pt, pq = ti, qi
        return list(pq)


def main():
    cfg = json.loads(sys.argv[1])
    ns = cfg["ns"]
    # ROS 2's default QoS: reliable, volatile, keep last 10.
    qos = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.History.KeepLast(10),
        Policy.Durability.Volatile,
    )
    dp = DomainParticipant(cfg["domain"])

    def topic(name, ty):
        return Topic(dp, f"rt{ns}/{name}", ty, qos=qos)

    traj = DataReader(dp, topic("arm_controller/joint_trajectory", JointTrajectory), qos=qos)
    grip = DataReader(dp, topic("gripper_controller/commands", Float64MultiArray), qos=qos)
    js = DataWriter(dp, topic("joint_states", JointState), qos=qos)
    img = DataWriter(dp, topic("camera/depth", Image), qos=qos)
    info = DataWriter(dp, topic("camera/info", CameraInfo), qos=qos)

    flags = {"freeze": False, "quit": False}

    def commands():
        for line in sys.stdin:
            word = line.strip()
            if word in flags:
                flags[word] = True
        flags["quit"] = True

    threading.Thread(target=commands, daemon=True).start()
    out_lock = threading.Lock()

    def report(obj):
        with out_lock:
            sys.stdout.write(json.dumps(obj) + "\n")
            sys.stdout.flush()

    w, h = cfg["width"], cfg["height"]
    depth = bytearray(int(500).to_bytes(2, "little") * (w * h))
    depth[0:2] = b"\0\0"
    k = [0.0] * 9
    k[0], k[2], k[4], k[5], k[8] = 27.0, 15.5, 27.0, 11.5, 1.0
    motion = Motion(time.time(), list(cfg["home"]), [])
    fingers = list(cfg["open"])
    goal = list(fingers)
    stall = cfg["stall"]
    last_js = last_img = 0.0
    last_tick = time.time()
    report("ready")
    while not flags["quit"]:
        now = time.time()
        for m in traj.take(N=100):
            q = motion.at(now)
            points = [(secs(p.time_from_start), list(p.positions)) for p in m.points]
            if not flags["freeze"] or not points:
                motion = Motion(now, q, points)
            report(
                {
                    "traj": {
                        "joint_names": list(m.joint_names),
                        "points": [
                            {
                                "t": secs(p.time_from_start),
                                "positions": list(p.positions),
                                "velocities": list(p.velocities),
                            }
                            for p in m.points
                        ],
                    }
                }
            )
        for m in grip.take(N=100):
            goal = [m.data[0], m.data[1]]
            report({"grip": list(m.data)})
        step = 0.1 * (now - last_tick)
        last_tick = now
        for i in range(2):
            d = min(max(goal[i] - fingers[i], -step), step)
            fingers[i] += d
            if goal[i] < stall[i]:
                fingers[i] = max(fingers[i], stall[i])
        st = stamp(now)
        if now - last_js >= 0.01:
            last_js = now
            header = Header(stamp=st, frame_id="")
            js.write(JointState(header, cfg["arm_names"], motion.at(now), [], []))
            js.write(JointState(header, cfg["finger_names"], list(fingers), [], []))
        if now - last_img >= 1.0 / 30.0:
            last_img = now
            header = Header(stamp=st, frame_id="camera_optical")
            roi = RegionOfInterest(0, 0, 0, 0, False)
            info.write(
                CameraInfo(header, h, w, "plumb_bob", [0.0] * 5, k, [0.0] * 9, [0.0] * 12, 0, 0, roi)
            )
            img.write(Image(header, h, w, "16UC1", 0, w * 2, list(depth)))
        time.sleep(0.002)


if __name__ == "__main__":
    main()

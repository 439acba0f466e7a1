"""An independent ROS 2 peer for the edge's ROS 2 test: Eclipse Cyclone DDS (the `cyclonedds`
binding, no ROS installation) with ROS 2's wire names — topics `rt/<ns>/...`, types
`geometry_msgs::msg::dds_::PoseWithCovarianceStamped_` and so on, plain CDR (XCDR1) as
rmw_cyclonedds_cpp writes it.

It subscribes `<ns>/asterism/pose`, `<ns>/tf` and `/diagnostics` by topic name (not through the built-in discovery
readers, which crashed this binding here), publishes `<ns>/odom` from a recorded odometry CSV
(`t_s,x,y,theta,var_x,var_y,var_theta`, paced in real time from the moment `--readers` subscriptions of
the edge match, `--lead-s` ahead, then standing still at the last sample), and publishes `<ns>/initialpose`
when told on standard input. It prints one JSON object per line:

  {"event": "ready"}                      entities made
  {"event": "odom_matched"}               the edge's odometry subscription matched; publishing
  {"event": "odom_done", "sent": n}       the recording's samples are all sent (standstill follows)
  {"pose": {"sec", "nanosec", "frame_id", "x", "y", "z", "qx", "qy", "qz", "qw", "covariance"}}
  {"tf": [{"sec", "nanosec", "frame_id", "child_frame_id", "x", "y", "z", "qx", "qy", "qz", "qw"}]}
  {"diagnostics": [{"sec", "nanosec", "level", "name", "message", "hardware_id", "values": {k: v}}]}
  {"event": "initialpose_sent"}

Standard input takes one JSON object per line: {"initialpose": {"x": m, "y": m, "theta": rad}} or
{"quit": true} (end of input also quits).

Usage: peer.py --domain D --namespace robot_0 --odometry odometry.csv [--readers 1] [--lead-s 3]
               [--rate-hz 30]
"""

import argparse
import json
import math
import sys
import threading
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: types.int32
    nanosec: types.uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: types.float64
    y: types.float64
    z: types.float64
    w: types.float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: types.array[types.float64, 36]


@dataclass
class PoseWithCovarianceStamped(
    IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"
):
    header: Header
    pose: PoseWithCovariance


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: types.sequence[TransformStamped]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: types.array[types.float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: types.uint8
    name: str
    message: str
    hardware_id: str
    values: types.sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: types.sequence[DiagnosticStatus]


# RViz's "2D Pose Estimate" covariance: x, y variance 0.25 m², yaw (π/12)² rad².
RVIZ_COVARIANCE = [0.0] * 36
RVIZ_COVARIANCE[0] = 0.25
RVIZ_COVARIANCE[7] = 0.25
RVIZ_COVARIANCE[35] = 0.06853891945200942

out_lock = threading.Lock()


def emit(obj):
    with out_lock:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()


def qos(reliable, depth):
    policies = [
        Policy.Reliability.Reliable(duration(seconds=1))
        if reliable
        else Policy.Reliability.BestEffort,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ]
    return Qos(*policies)


def stamp(t_s):
    sec = math.floor(t_s)
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)


def yaw_quaternion(theta):
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def read_csv(path):
    rows = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line or line.startswith("#") or line.startswith("t_s"):
                continue
            rows.append([float(v) for v in line.split(",")])
    return rows


def odometry_message(row):
    t, x, y, theta, vx, vy, vt = row
    cov = [0.0] * 36
    cov[0], cov[7], cov[35] = vx, vy, vt
    cov[14] = cov[21] = cov[28] = 1e6
    return Odometry(
        header=Header(stamp=stamp(t), frame_id="odom"),
        child_frame_id="base_link",
        pose=PoseWithCovariance(
            pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=yaw_quaternion(theta)),
            covariance=cov,
        ),
        twist=TwistWithCovariance(
            twist=Twist(linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)),
            covariance=[0.0] * 36,
        ),
    )


def publish_odometry(writer, rows, readers, lead_s, rate_hz, stop):
    """Waits for `readers` subscriptions of the edge, then sends the rows paced by their stamps,
    `lead_s` ahead, then the last row again at `rate_hz` with increasing stamps until `stop`."""
    while not stop.is_set() and len(writer.get_matched_subscriptions()) < readers:
        time.sleep(0.01)
    # Matching is seen from each side on its own: give the edge's reader time to match this
    # writer too, or the first samples are lost there.
    if stop.wait(0.2):
        return
    emit({"event": "odom_matched"})
    start = time.monotonic()
    t0 = rows[0][0]
    for row in rows:
        due = start + (row[0] - t0) - lead_s
        delay = due - time.monotonic()
        if delay > 0:
            if stop.wait(delay):
                return
        writer.write(odometry_message(row))
        # A burst (the lead) must not outrun a best-effort reader's history.
        time.sleep(0.002)
    emit({"event": "odom_done", "sent": len(rows)})
    last = list(rows[-1])
    while not stop.wait(1.0 / rate_hz):
        last[0] += 1.0 / rate_hz
        writer.write(odometry_message(last))


def pose_json(m):
    p = m.pose.pose
    return {
        "sec": m.header.stamp.sec,
        "nanosec": m.header.stamp.nanosec,
        "frame_id": m.header.frame_id,
        "x": p.position.x,
        "y": p.position.y,
        "z": p.position.z,
        "qx": p.orientation.x,
        "qy": p.orientation.y,
        "qz": p.orientation.z,
        "qw": p.orientation.w,
        "covariance": list(m.pose.covariance),
    }


def tf_json(m):
    return [
        {
            "sec": t.header.stamp.sec,
            "nanosec": t.header.stamp.nanosec,
            "frame_id": t.header.frame_id,
            "child_frame_id": t.child_frame_id,
            "x": t.transform.translation.x,
            "y": t.transform.translation.y,
            "z": t.transform.translation.z,
            "qx": t.transform.rotation.x,
            "qy": t.transform.rotation.y,
            "qz": t.transform.rotation.z,
            "qw": t.transform.rotation.w,
        }
        for t in m.transforms
    ]


def diagnostics_json(m):
    return [
        {
            "sec": m.header.stamp.sec,
            "nanosec": m.header.stamp.nanosec,
            "level": s.level,
            "name": s.name,
            "message": s.message,
            "hardware_id": s.hardware_id,
            "values": {kv.key: kv.value for kv in s.values},
        }
        for s in m.status
    ]


def read_loop(pose_reader, tf_reader, diagnostics_reader, stop):
    while not stop.is_set():
        got = False
        for m in diagnostics_reader.take(N=100):
            if isinstance(m, DiagnosticArray):
                emit({"diagnostics": diagnostics_json(m)})
                got = True
        for m in pose_reader.take(N=100):
            if isinstance(m, PoseWithCovarianceStamped):
                emit({"pose": pose_json(m)})
                got = True
        for m in tf_reader.take(N=100):
            if isinstance(m, TFMessage):
                emit({"tf": tf_json(m)})
                got = True
        if not got:
            time.sleep(0.005)


def commands(initial_writer, stop):
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        cmd = json.loads(line)
        if "initialpose" in cmd:
            p = cmd["initialpose"]
            m = PoseWithCovarianceStamped(
                header=Header(stamp=stamp(time.time()), frame_id="map"),
                pose=PoseWithCovariance(
                    pose=Pose(
                        position=Point(x=p["x"], y=p["y"], z=0.0),
                        orientation=yaw_quaternion(p["theta"]),
                    ),
                    covariance=list(RVIZ_COVARIANCE),
                ),
            )
            initial_writer.write(m)
            emit({"event": "initialpose_sent"})
        if cmd.get("quit"):
            break
    stop.set()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--namespace", required=True, help="without the leading slash: robot_0")
    ap.add_argument("--odometry", required=True)
    ap.add_argument("--readers", type=int, default=1, help="odometry subscriptions to wait for")
    ap.add_argument("--lead-s", type=float, default=3.0)
    ap.add_argument("--rate-hz", type=float, default=30.0)
    args = ap.parse_args()
    ns = args.namespace.strip("/")
    dp = DomainParticipant(args.domain)
    pose_topic = Topic(dp, f"rt/{ns}/asterism/pose", PoseWithCovarianceStamped)
    tf_topic = Topic(dp, f"rt/{ns}/tf", TFMessage)
    odom_topic = Topic(dp, f"rt/{ns}/odom", Odometry)
    initial_topic = Topic(dp, f"rt/{ns}/initialpose", PoseWithCovarianceStamped)
    pose_reader = DataReader(dp, pose_topic, qos=qos(True, 100))
    tf_reader = DataReader(dp, tf_topic, qos=qos(True, 100))
    diagnostics_topic = Topic(dp, "rt/diagnostics", DiagnosticArray)
    diagnostics_reader = DataReader(dp, diagnostics_topic, qos=qos(True, 100))
    odom_writer = DataWriter(dp, odom_topic, qos=qos(True, 100))
    initial_writer = DataWriter(dp, initial_topic, qos=qos(True, 10))
    rows = read_csv(args.odometry)
    stop = threading.Event()
    emit({"event": "ready"})
    threads = [
        threading.Thread(
            target=publish_odometry,
            args=(odom_writer, rows, args.readers, args.lead_s, args.rate_hz, stop),
            daemon=True,
        ),
        threading.Thread(
            target=read_loop,
            args=(pose_reader, tf_reader, diagnostics_reader, stop),
            daemon=True,
        ),
    ]
    for t in threads:
        t.start()
    commands(initial_writer, stop)
    for t in threads:
        t.join(timeout=2)


if __name__ == "__main__":
    main()

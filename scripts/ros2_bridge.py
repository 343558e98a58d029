#!/usr/bin/env python3
"""Streams a live ROS 2 robot into a new Mapwright session.

    python3 scripts/ros2_bridge.py --to http://HOST:8080 [--name N] [--mode improved]
                                   [--config F.toml] [--token T] [--topic /scan ...]

It creates the session, then subscribes (as raw CDR, so nothing is decoded
here) to every `sensor_msgs/msg/LaserScan`, `sensor_msgs/msg/Imu` and
`nav_msgs/msg/Odometry` topic it discovers, or to the `--topic` ones, and to
`/tf_static` (the laser's mounting) — and to `/tf` where the robot publishes
no odometry topic, since its odom → base transform is then the odometry —
and sends each message as one frame of
the ingest framing (`engine/src/logs/ingest.rs`) over
`/api/sessions/{id}/ingest` (the engine times it by its header stamp). Topics that appear
later are picked up within a second. Ctrl-C ends the log: the server then
finishes the map, which the web app shows live all along.

Needs a sourced ROS 2 install (rclpy) and `pip install websockets` (tested with
15.0.1). Everything but `main`'s ROS part is plain Python, which
`tests/python/test_ros2_bridge.py` drives against a real server.
"""

import argparse
import json
import struct
import sys
import urllib.error
import urllib.request

from websockets.exceptions import ConnectionClosed, WebSocketException
from websockets.sync.client import connect

LASER_SCAN = "sensor_msgs/msg/LaserScan"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
#: The sensor types the engine reads.
SENSOR_TYPES = (LASER_SCAN, IMU, ODOMETRY)
FRAMING_VERSION = 1


class BridgeError(Exception):
    """The server refused something; the message says what."""


def _string(s):
    b = s.encode()[:0xFFFF]
    return struct.pack("<H", len(b)) + b


def channel_frame(channel, topic, message_type):
    """Announces a channel: its topic and ROS 2 message type."""
    return struct.pack("<BBH", FRAMING_VERSION, 0, channel) + _string(topic) + _string(message_type)


def message_frame(channel, time_ns, cdr):
    """One message: its time and its CDR bytes (encapsulation header included)."""
    return struct.pack("<BBHq", FRAMING_VERSION, 1, channel, time_ns) + cdr


class Ingest:
    """A session on a Mapwright server and the WebSocket that feeds it."""

    def __init__(self, base_url, name, mode=None, config=None, token=None):
        self.base = base_url.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        body = {"name": name}
        if mode:
            body["mode"] = mode
        if config:
            body["config"] = config
        request = urllib.request.Request(
            self.base + "/api/sessions", data=json.dumps(body).encode(), method="POST",
            headers={"Content-Type": "application/json", **headers})
        try:
            with urllib.request.urlopen(request, timeout=30) as r:
                self.session = json.loads(r.read())["id"]
        except urllib.error.HTTPError as e:
            raise BridgeError(f"cannot create a session: {e.code} {e.read().decode(errors='replace')}")
        except OSError as e:
            raise BridgeError(f"cannot reach {self.base}: {e}")
        ws_url = self.base.replace("http", "ws", 1) + f"/api/sessions/{self.session}/ingest"
        try:
            self.ws = connect(ws_url, additional_headers=headers, compression=None)
        except (OSError, WebSocketException) as e:
            raise BridgeError(f"cannot open {ws_url}: {e}")
        self.channels = {}
        self.sent = 0

    @property
    def watch_url(self):
        return f"{self.base}/?session={self.session}"

    def send(self, topic, message_type, cdr, received_ns):
        """Sends one message. The engine times it by its header stamp; the
        time it was received stands in for a message that has none."""
        try:
            if topic not in self.channels:
                self.channels[topic] = len(self.channels)
                self.ws.send(channel_frame(self.channels[topic], topic, message_type))
            self.ws.send(message_frame(self.channels[topic], received_ns, bytes(cdr)))
        except ConnectionClosed as e:
            raise BridgeError(f"the server closed the stream ({e}); "
                              f"its reason is the session's error: {self.base}/api/sessions/{self.session}")
        self.sent += 1

    def close(self):
        """Ends the log; the server finishes the map."""
        self.ws.close()


def _parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--to", required=True, help="the server, e.g. http://127.0.0.1:8080")
    p.add_argument("--name", default="ros2 robot", help="session name")
    p.add_argument("--mode", choices=["baseline", "improved"], help="SLAM mode (server default if left out)")
    p.add_argument("--config", type=argparse.FileType("r"), help="TOML over the default config")
    p.add_argument("--token", help="the server's write token")
    p.add_argument("--topic", action="append", default=[],
                   help="forward only this topic (repeatable; /tf_static always goes)")
    return p.parse_args(argv)


def main(argv=None):
    args = _parse_args(argv)
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosidl_runtime_py.utilities import get_message

    config = args.config.read() if args.config else None
    ingest = Ingest(args.to, args.name, args.mode, config, args.token)
    print(f"streaming into session {ingest.session}; watch: {ingest.watch_url}", flush=True)
    rclpy.init()
    node = Node("mapwright_bridge")
    # Latched, as tf_static is published; best effort takes either kind of
    # sensor publisher, with room for a burst while a send waits.
    latched = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sensors = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
    subscriptions = {}

    def forward(topic, message_type):
        # A BridgeError raised here leaves rclpy.spin, and main, with it.
        return lambda cdr: ingest.send(topic, message_type, cdr, node.get_clock().now().nanoseconds)

    def discover():
        graph = node.get_topic_names_and_types()
        has_odometry = any(ODOMETRY in types for _, types in graph)
        for topic, types in graph:
            if topic in subscriptions:
                continue
            # A namespaced robot's too (/robot1/tf_static, /robot1/tf).
            if topic.endswith("/tf_static") and TF_MESSAGE in types:
                message_type, qos = TF_MESSAGE, latched
            elif topic.endswith("/tf") and TF_MESSAGE in types and not has_odometry:
                message_type, qos = TF_MESSAGE, sensors
            elif (not args.topic or topic in args.topic) and (
                    found := [t for t in types if t in SENSOR_TYPES]):
                message_type, qos = found[0], sensors
            else:
                continue
            subscriptions[topic] = node.create_subscription(
                get_message(message_type), topic, forward(topic, message_type), qos, raw=True)
            node.get_logger().info(f"forwarding {topic} ({message_type})")

    discover()
    node.create_timer(1.0, discover)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        ingest.close()
        print(f"sent {ingest.sent} messages; the session finishes on the server", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    try:
        main()
    except BridgeError as e:
        sys.exit(f"ros2_bridge: {e}")

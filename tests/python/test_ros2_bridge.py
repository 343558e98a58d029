"""`scripts/ros2_bridge.py` without ROS: a ROS 2 MCAP's raw CDR messages, sent
as the bridge's subscriptions hand them over (timed as received, here all
but at once, to a stand-in for rclpy), map on the server exactly as
`mapwright run` maps the file; a stream the server refuses is a clear error.
rclpy itself needs a ROS 2 install, which CI does not have."""

import importlib.util
import sys
import time
import types

import pytest
from mcap.reader import make_reader

from test_server import REPO, SAMPLE, TOKEN, Server

spec = importlib.util.spec_from_file_location("ros2_bridge", REPO / "scripts" / "ros2_bridge.py")
bridge = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bridge)


@pytest.fixture(scope="module")
def sample_mcap(tmp_path_factory, mapwright):
    path = tmp_path_factory.mktemp("bridge") / "sample.mcap"
    mapwright("convert", SAMPLE, path)
    return path


def messages(path):
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            yield schema.name, channel.topic, message


class FakeRos:
    """Just enough of rclpy for `main`: the graph lists `topics`, and
    spinning hands each of `messages` to its topic's subscription as raw
    bytes, then stops as Ctrl-C would."""

    def __init__(self, topics, messages):
        self.topics, self.messages, self.subscriptions = topics, messages, {}
        ros = self

        class Node:
            def __init__(self, name):
                pass

            def get_topic_names_and_types(self):
                return ros.topics

            def create_subscription(self, msg_class, topic, callback, qos, raw=False):
                assert raw and msg_class == ("class of", ros.types[topic])
                ros.subscriptions[topic] = (callback, qos)
                return topic

            def create_timer(self, period, callback):
                pass

            def get_clock(self):
                return types.SimpleNamespace(now=lambda: types.SimpleNamespace(nanoseconds=time.time_ns()))

            def get_logger(self):
                return types.SimpleNamespace(info=lambda m: None)

            def destroy_node(self):
                pass

        def spin(node):
            for _, topic, message in self.messages:
                if topic in self.subscriptions:
                    self.subscriptions[topic][0](message.data)
            raise KeyboardInterrupt

        self.types = {t: ts[0] for t, ts in topics}
        qos = types.SimpleNamespace(
            QoSProfile=lambda **kw: kw,
            DurabilityPolicy=types.SimpleNamespace(TRANSIENT_LOCAL="transient_local"),
            ReliabilityPolicy=types.SimpleNamespace(BEST_EFFORT="best_effort"))
        self.modules = {
            "rclpy": types.SimpleNamespace(init=lambda: None, spin=spin, try_shutdown=lambda: None),
            "rclpy.node": types.SimpleNamespace(Node=Node),
            "rclpy.qos": qos,
            "rosidl_runtime_py": types.SimpleNamespace(),
            "rosidl_runtime_py.utilities": types.SimpleNamespace(get_message=lambda t: ("class of", t)),
        }


def test_bridged_messages_map_as_the_file_does(sample_mcap, mapwright, tmp_path, monkeypatch, capsys):
    mapwright("run", sample_mcap, "--mode", "improved", "--out", tmp_path / "run")
    ros = FakeRos([("/scan", [bridge.LASER_SCAN]), ("/odom", [bridge.ODOMETRY]),
                   ("/scan_odom", [bridge.ODOMETRY]), ("/tf_static", [bridge.TF_MESSAGE]),
                   ("/tf", [bridge.TF_MESSAGE]), ("/chatter", ["std_msgs/msg/String"])],
                  list(messages(sample_mcap)))
    for name, module in ros.modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    server = Server(tmp_path / "data")
    try:
        bridge.main(["--to", f"http://{server.host}:{server.port}", "--name", "bridged",
                     "--mode", "improved", "--token", TOKEN])
        # The sensors best effort, tf_static latched; /tf and the rest left alone.
        assert {t: q.get("reliability", q.get("durability")) for t, (_, q) in ros.subscriptions.items()} == {
            "/scan": "best_effort", "/odom": "best_effort", "/scan_odom": "best_effort",
            "/tf_static": "transient_local"}
        out = capsys.readouterr().out
        sid = out.split("into session ")[1].split(";")[0]
        assert "sent 5558 messages" in out, out
        s = server.wait(sid)
        assert s["state"] == "finished", s
        assert s["summary"]["mode"] == "improved" and s["summary"]["scans"] == 1852
        status, tum = server.request("GET", f"/api/sessions/{sid}/trajectory.tum")
        assert status == 200
        assert tum == (tmp_path / "run" / "trajectory.tum").read_bytes()
    finally:
        server.stop()


def test_a_robot_without_an_odometry_topic_sends_its_tf(tf_odometry_sample, mapwright, tmp_path,
                                                       monkeypatch, capsys):
    """Where no odometry topic is published, /tf carries the odometry: the
    bridge forwards it, and the map is the file's."""
    _, tf_only, _ = tf_odometry_sample
    mapwright("run", tf_only, "--out", tmp_path / "run")
    ros = FakeRos([("/scan", [bridge.LASER_SCAN]), ("/tf_static", [bridge.TF_MESSAGE]),
                   ("/tf", [bridge.TF_MESSAGE])], list(messages(tf_only)))
    for name, module in ros.modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    server = Server(tmp_path / "data")
    try:
        bridge.main(["--to", f"http://{server.host}:{server.port}", "--name", "tf", "--token", TOKEN])
        assert sorted(ros.subscriptions) == ["/scan", "/tf", "/tf_static"]
        sid = capsys.readouterr().out.split("into session ")[1].split(";")[0]
        s = server.wait(sid)
        assert s["state"] == "finished" and s["warnings"] == [], s
        tum = server.request("GET", f"/api/sessions/{sid}/trajectory.tum")[1]
        assert tum == (tmp_path / "run" / "trajectory.tum").read_bytes()
    finally:
        server.stop()


def test_a_refused_stream_is_a_clear_error(tmp_path):
    server = Server(tmp_path / "data")
    try:
        url = f"http://{server.host}:{server.port}"
        with pytest.raises(bridge.BridgeError, match="401"):
            bridge.Ingest(url, "no token")
        ingest = bridge.Ingest(url, "garbage", token=TOKEN)
        # A scan whose CDR body is cut off: the engine fails the session and
        # the server closes the stream, which the next sends report.
        with pytest.raises(bridge.BridgeError, match="closed the stream"):
            for _ in range(200):
                ingest.send("/scan", bridge.LASER_SCAN, b"\0\1\0\0" + bytes(12), 0)
                time.sleep(0.01)
        s = server.wait(ingest.session)
        assert s["state"] == "failed" and "truncated or wrong message type" in s["error"], s
    finally:
        server.stop()

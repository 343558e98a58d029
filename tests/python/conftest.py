"""Shared fixtures: where the binary and the shared data live."""

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def mapwright():
    """Runs the mapwright binary (built by scripts/test.sh) and returns stdout."""
    binary = os.environ.get("MAPWRIGHT_BIN", str(REPO / "target" / "debug" / "mapwright"))
    if not Path(binary).exists():
        pytest.fail(f"{binary} not built; run scripts/test.sh or set MAPWRIGHT_BIN")

    def run(*args, check=True):
        proc = subprocess.run([binary, *map(str, args)], capture_output=True, text=True)
        if check and proc.returncode != 0:
            raise AssertionError(f"mapwright {' '.join(map(str, args))} failed:\n{proc.stderr}")
        return proc

    return run


@pytest.fixture(scope="session")
def info(mapwright):
    """`mapwright info --json` as a dict, with streams keyed by topic."""

    def get(path):
        out = json.loads(mapwright("info", path, "--json").stdout)
        out["by_topic"] = {s["topic"]: s for s in out["streams"]}
        return out

    return get


@pytest.fixture
def data():
    return DATA


@pytest.fixture(scope="session")
def tf_odometry_sample(tmp_path_factory, mapwright):
    """The bundled sample as ROS 2 MCAP twice: as `convert` writes it (with
    /odom), and as slam_toolbox takes a bag: no odometry topic, the wheel
    odometry only as /tf's odom → base_footprint (beside a wheel's
    transform), the laser mounted through two static transforms that
    compose to the first file's one. Returns both paths."""
    import math

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcap_ros2.writer import Writer as Ros2Writer

    tmp_path = tmp_path_factory.mktemp("tf-odometry")
    sample = REPO / "assets" / "sample" / "aces-first-300s.clf.gz"
    with_odom = tmp_path / "odom.mcap"
    mapwright("convert", sample, with_odom)
    tf_only = tmp_path / "tf.mcap"

    def transform(parent, child, stamp, x, y, yaw):
        return {
            "header": {"stamp": stamp, "frame_id": parent},
            "child_frame_id": child,
            "transform": {
                "translation": {"x": x, "y": y, "z": 0.1},
                "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
            },
        }

    with open(with_odom, "rb") as src, open(tf_only, "wb") as out:
        reader = make_reader(src, decoder_factories=[DecoderFactory()])
        writer = Ros2Writer(out)
        schemas = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if schema.name not in schemas:
                schemas[schema.name] = writer.register_msgdef(schema.name, schema.data.decode())
            t = message.log_time
            if channel.topic == "/tf_static":
                # base_link → laser (identity here) as two links whose
                # composition is it: turned 90° and back.
                (laser,) = decoded.transforms
                assert (laser.header.frame_id, laser.child_frame_id) == ("base_link", "laser")
                assert laser.transform.translation.x == 0.0 and laser.transform.rotation.w == 1.0
                stamp = {"sec": 0, "nanosec": 0}
                chain = [transform("base_footprint", "base_link", stamp, 0.25, 0.0, math.pi / 2),
                         transform("base_link", "laser", stamp, 0.0, 0.25, -math.pi / 2)]
                writer.write_message("/tf_static", schemas[schema.name], {"transforms": chain}, t, t)
            elif channel.topic == "/odom":
                p = decoded.pose.pose
                yaw = 2 * math.atan2(p.orientation.z, p.orientation.w)
                stamp = {"sec": decoded.header.stamp.sec, "nanosec": decoded.header.stamp.nanosec}
                transforms = [transform("base_link", "left_wheel", stamp, 0.0, 0.2, 1.0),
                              transform("odom", "base_footprint", stamp, p.position.x, p.position.y, yaw)]
                # /tf_static came first, so its schema is registered.
                tf_schema = schemas["tf2_msgs/msg/TFMessage"]
                writer.write_message("/tf", tf_schema, {"transforms": transforms}, t, t)
            elif channel.topic == "/scan":
                writer.write_message("/scan", schemas[schema.name], decoded, t, t)
        writer.finish()
    return with_odom, tf_only

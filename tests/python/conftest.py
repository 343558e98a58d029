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
    compose to the first file's one; and that bag again with the laser hung
    upside down, its scans mirrored. Returns the three paths."""
    import math

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcap_ros2.writer import Writer as Ros2Writer

    tmp_path = tmp_path_factory.mktemp("tf-odometry")
    sample = REPO / "assets" / "sample" / "aces-first-300s.clf.gz"
    with_odom = tmp_path / "odom.mcap"
    mapwright("convert", sample, with_odom)
    tf_only = tmp_path / "tf.mcap"
    upside_down = tmp_path / "upside-down.mcap"

    def transform(parent, child, stamp, x, y, yaw, roll=0.0):
        # Rz(yaw) · Rx(roll).
        c1, s1, c2, s2 = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(roll / 2), math.sin(roll / 2)
        return {
            "header": {"stamp": stamp, "frame_id": parent},
            "child_frame_id": child,
            "transform": {
                "translation": {"x": x, "y": y, "z": 0.1},
                "rotation": {"x": c1 * s2, "y": s1 * s2, "z": s1 * c2, "w": c1 * c2},
            },
        }

    with open(with_odom, "rb") as src, open(tf_only, "wb") as out, open(upside_down, "wb") as out_down:
        reader = make_reader(src, decoder_factories=[DecoderFactory()])
        writers = {"up": Ros2Writer(out), "down": Ros2Writer(out_down)}
        schemas = {k: {} for k in writers}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            t = message.log_time
            for kind, writer in writers.items():
                if schema.name not in schemas[kind]:
                    schemas[kind][schema.name] = writer.register_msgdef(schema.name, schema.data.decode())
                write = lambda topic, msg: writer.write_message(topic, schemas[kind][schema.name], msg, t, t)
                roll = math.pi if kind == "down" else 0.0
                if channel.topic == "/tf_static":
                    # base_link → laser (identity here) as two links whose
                    # composition is it: turned 90° and back (and, hung
                    # upside down, rolled over).
                    (laser,) = decoded.transforms
                    assert (laser.header.frame_id, laser.child_frame_id) == ("base_link", "laser")
                    assert laser.transform.translation.x == 0.0 and laser.transform.rotation.w == 1.0
                    stamp = {"sec": 0, "nanosec": 0}
                    chain = [transform("base_footprint", "base_link", stamp, 0.25, 0.0, math.pi / 2),
                             transform("base_link", "laser", stamp, 0.0, 0.25, -math.pi / 2, roll)]
                    write("/tf_static", {"transforms": chain})
                elif channel.topic == "/odom":
                    p = decoded.pose.pose
                    yaw = 2 * math.atan2(p.orientation.z, p.orientation.w)
                    stamp = {"sec": decoded.header.stamp.sec, "nanosec": decoded.header.stamp.nanosec}
                    transforms = [transform("base_link", "left_wheel", stamp, 0.0, 0.2, 1.0),
                                  transform("odom", "base_footprint", stamp, p.position.x, p.position.y, yaw)]
                    # /tf_static came first, so its schema is registered.
                    tf_schema = schemas[kind]["tf2_msgs/msg/TFMessage"]
                    writer.write_message("/tf", tf_schema, {"transforms": transforms}, t, t)
                elif channel.topic == "/scan" and kind == "up":
                    write("/scan", decoded)
                elif channel.topic == "/scan":
                    # Upside down the laser sees the plane mirrored: its
                    # first beam at the upright one's last angle, negated.
                    mirrored = {name: getattr(decoded, name) for name in decoded.__slots__}
                    mirrored["angle_min"], mirrored["angle_max"] = -decoded.angle_max, -decoded.angle_min
                    mirrored["ranges"] = list(reversed(decoded.ranges))
                    mirrored["intensities"] = list(reversed(decoded.intensities))
                    write("/scan", mirrored)
        for writer in writers.values():
            writer.finish()
    return with_odom, tf_only, upside_down

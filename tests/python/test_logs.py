"""Mapwright's readers and MCAP writer checked against independent
implementations: the `mcap` / `mcap-ros2-support` packages and `rosbags`."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.highlevel import AnyReader

ROSBAGS_CONVERT = str(Path(sys.executable).parent / "rosbags-convert")


def rosbags_messages(path):
    """Every message of a ROS 1 or ROS 2 bag, decoded by rosbags."""
    out = []
    with AnyReader([Path(path)]) as reader:
        for conn, stamp, raw in reader.messages():
            out.append((conn.topic, reader.deserialize(raw, conn.msgtype)))
    return out


def mcap_messages(path):
    """Every message of an MCAP, decoded by mcap-ros2-support."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.append((channel.topic, message.log_time, decoded))
    return out


def scan_ranges(messages, topic="/scan"):
    return [list(m[-1].ranges) for m in messages if m[0] == topic]


def stamp_ns(header):
    stamp = header.stamp
    return stamp.sec * 1_000_000_000 + (stamp.nanosec if hasattr(stamp, "nanosec") else stamp.nsec)


@pytest.mark.parametrize(
    "rel",
    ["ros1-ccny-laser-scan-matcher-demo/demo.bag", "ros1-robot-localization-husky/test1.bag"],
)
def test_converted_bag_matches_rosbags(rel, data, mapwright, tmp_path):
    """`convert` writes what rosbags reads from the original bag."""
    src = data / rel
    out = tmp_path / "out.mcap"
    mapwright("convert", src, out)
    theirs = rosbags_messages(src)
    ours = mcap_messages(out)
    known = {
        "sensor_msgs/msg/LaserScan",
        "sensor_msgs/msg/Imu",
        "nav_msgs/msg/Odometry",
        "sensor_msgs/msg/NavSatFix",
    }
    with AnyReader([src]) as r:
        topics = {c.topic for c in r.connections if c.msgtype in known}
    for topic in topics:
        a = [m for t, m in theirs if t == topic]
        b = [m for t, _, m in ours if t == topic]
        assert len(a) == len(b) > 0, topic
        assert [stamp_ns(m.header) for m in a] == [stamp_ns(m.header) for m in b], topic
        if hasattr(a[0], "ranges"):
            assert [list(m.ranges) for m in a] == [list(m.ranges) for m in b]
        if hasattr(a[0], "angular_velocity"):
            assert [m.angular_velocity.z for m in a] == [m.angular_velocity.z for m in b]
        if hasattr(a[0], "twist"):
            assert [m.twist.twist.linear.x for m in a] == [m.twist.twist.linear.x for m in b]
            assert [m.pose.pose.orientation.w for m in a] == [m.pose.pose.orientation.w for m in b]
        if hasattr(a[0], "latitude"):
            fields = lambda m: (m.status.status, m.status.service, m.latitude, m.longitude,
                                m.altitude, list(m.position_covariance), m.position_covariance_type)
            assert [fields(m) for m in a] == [fields(m) for m in b]


@pytest.mark.parametrize(
    "args,suffix",
    [
        (["--dst-storage", "mcap", "--compress", "zstd", "--compress-mode", "storage"], ""),
        (["--compress", "bz2"], ".bag"),
        (["--compress", "lz4"], ".bag"),
    ],
    ids=["ros2-mcap-zstd-chunks", "ros1-bz2-chunks", "ros1-lz4-chunks"],
)
def test_reads_what_rosbags_writes(args, suffix, data, info, tmp_path):
    """ROS 2 MCAP with zstd chunks and ROS 1 bags with bz2 / lz4 chunks, written
    by rosbags from the Husky bag, give the same counts as the original."""
    src = data / "ros1-robot-localization-husky/test1.bag"
    dst = tmp_path / ("out" + suffix)
    subprocess.run([ROSBAGS_CONVERT, "--src", str(src), "--dst", str(dst), *args], check=True)
    if not suffix:
        dst = next(dst.glob("*.mcap"))
        with open(dst, "rb") as f:
            chunks = {c.compression for c in make_reader(f).get_summary().chunk_indexes}
        assert chunks == {"zstd"}
    original = info(src)["by_topic"]
    converted = info(dst)["by_topic"]
    for topic in ["/imu/data", "/husky_velocity_controller/odom", "/fix"]:
        assert converted[topic]["count"] == original[topic]["count"], topic
        assert converted[topic]["kind"] == original[topic]["kind"]


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_reads_python_written_mcap(compression, mapwright, info, tmp_path):
    """An MCAP written by mcap-ros2-support reads with the values it was given,
    and survives `convert` unchanged."""
    from mcap.writer import CompressionType

    ctype = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}[compression]
    path = tmp_path / "py.mcap"
    header = "std_msgs/Header header\n"
    scan_def = (
        header
        + "float32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\n"
        "float32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities\n"
        "================================================================================\n"
        "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
        "================================================================================\n"
        "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
    expected = []
    with open(path, "wb") as f:
        w = Ros2Writer(f, compression=ctype, chunk_size=4096)
        schema = w.register_msgdef("sensor_msgs/msg/LaserScan", scan_def)
        for i in range(50):
            ranges = [1.0 + 0.01 * i + 0.001 * k for k in range(90)]
            ranges[7] = math.inf
            expected.append(ranges)
            msg = {
                "header": {"stamp": {"sec": 100 + i // 10, "nanosec": (i % 10) * 100_000_000}, "frame_id": "laser"},
                "angle_min": -1.5, "angle_max": 1.5, "angle_increment": 3.0 / 89, "time_increment": 0.0,
                "scan_time": 0.1, "range_min": 0.1, "range_max": 30.0, "ranges": ranges, "intensities": [],
            }
            t = (100 + i * 0.1) * 1e9
            w.write_message("/front_scan", schema, msg, log_time=int(t), publish_time=int(t))
        w.finish()
    got = info(path)
    s = got["by_topic"]["/front_scan"]
    assert (s["count"], s["beams"], s["kind"]) == (50, [90, 90], "scan")
    assert abs(got["duration_s"] - 4.9) < 1e-9
    out = tmp_path / "back.mcap"
    mapwright("convert", path, out)
    back = mcap_messages(out)
    import struct

    as_f32 = lambda v: [struct.unpack("f", struct.pack("f", x))[0] for x in v]
    assert scan_ranges(back, "/front_scan") == [as_f32(r) for r in expected]


def test_carmen_conversion_matches_the_text(data, mapwright, tmp_path):
    """mit-csail's FLASER lines, parsed here with plain Python, equal the
    converted MCAP's scans and scan odometry."""
    import gzip

    src = data / "mit-csail/mit-csail.clf.gz"
    lines = [l.split() for l in gzip.open(src, "rt") if l.startswith("FLASER")]
    out = tmp_path / "csail.mcap"
    mapwright("convert", src, out)
    msgs = mcap_messages(out)
    scans = [m for t, _, m in msgs if t == "/scan"]
    odom = [m for t, _, m in msgs if t == "/scan_odom"]
    assert len(scans) == len(lines) == len(odom) == 1988
    for fields, scan, od in zip(lines[::97], scans[::97], odom[::97]):
        n = int(fields[1])
        import struct

        assert list(scan.ranges) == [struct.unpack("f", struct.pack("f", float(r)))[0] for r in fields[2 : 2 + n]]
        assert abs(od.pose.pose.position.x - float(fields[2 + n + 3])) < 1e-9
        sec, _, frac = fields[-3].partition(".")
        assert stamp_ns(scan.header) == int(sec) * 10**9 + int(frac.ljust(9, "0"))
    assert abs(scans[0].angle_min + math.pi / 2) < 1e-6
    assert abs(scans[0].angle_max - math.pi / 2) < 1e-5


def test_bad_input_is_a_clear_error(mapwright, tmp_path):
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\xff" * 64)
    proc = mapwright("info", bad, check=False)
    assert proc.returncode != 0
    assert "ROS 1 bag" in proc.stderr and "byte 13" in proc.stderr, proc.stderr
    assert "panicked" not in proc.stderr


def test_a_log_given_as_a_tum_reference_asks_for_the_original(data, mapwright, tmp_path):
    traj = tmp_path / "t.tum"
    traj.write_text("1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n")
    corrected = data / "radish-corrected" / "csail-corrected.log.gz"
    proc = mapwright("eval", traj, "--reference", corrected, check=False)
    assert proc.returncode != 0
    assert "is a log, not a TUM trajectory" in proc.stderr and "--original" in proc.stderr, proc.stderr
    proc = mapwright("eval", traj, "--reference", traj)
    assert "ATE: RMSE 0.0000 m" in proc.stdout, proc.stdout


def test_eval_writes_each_poses_error_after_an_independent_alignment(mapwright, tmp_path):
    # A reference curve, and an estimate that is it moved rigidly with a few
    # centimetres of wobble: the per-pose errors must be what a 2D Umeyama
    # alignment computed here gives, and their RMS the printed ATE.
    ref, est = [], []
    c, s = math.cos(0.4), math.sin(0.4)
    for i in range(50):
        x, y, th = 0.3 * i, 2.0 * math.sin(0.1 * i), 0.1 * i
        wx, wy = 0.03 * math.sin(1.7 * i), 0.02 * math.cos(2.3 * i)
        ref.append((1.0 + 0.1 * i, x, y, th))
        est.append((1.0 + 0.1 * i, c * x - s * y + 3.0 + wx, s * x + c * y - 2.0 + wy, th + 0.4))

    def tum(rows):
        return "".join(f"{t:.9f} {x:.9f} {y:.9f} 0 0 0 {math.sin(a / 2):.12f} {math.cos(a / 2):.12f}\n" for t, x, y, a in rows)

    (tmp_path / "ref.tum").write_text(tum(ref))
    (tmp_path / "est.tum").write_text(tum(est))
    errors = tmp_path / "errors.tsv"
    proc = mapwright("eval", tmp_path / "est.tum", "--reference", tmp_path / "ref.tum", "--errors", errors)
    rows = [list(map(float, line.split())) for line in errors.read_text().splitlines() if not line.startswith("#")]
    assert len(rows) == 50
    # Umeyama in 2D, no scale.
    n = len(ref)
    me = [sum(e[k] for e in est) / n for k in (1, 2)]
    mr = [sum(r[k] for r in ref) / n for k in (1, 2)]
    sxx = sum((r[1] - mr[0]) * (e[1] - me[0]) + (r[2] - mr[1]) * (e[2] - me[1]) for e, r in zip(est, ref))
    sxy = sum((r[2] - mr[1]) * (e[1] - me[0]) - (r[1] - mr[0]) * (e[2] - me[1]) for e, r in zip(est, ref))
    a = math.atan2(sxy, sxx)
    ca, sa = math.cos(a), math.sin(a)
    tx, ty = mr[0] - (ca * me[0] - sa * me[1]), mr[1] - (sa * me[0] + ca * me[1])
    for row, e, r in zip(rows, est, ref):
        ax, ay = ca * e[1] - sa * e[2] + tx, sa * e[1] + ca * e[2] + ty
        assert abs(row[0] - r[0]) < 1e-6 and abs(row[5] - r[1]) < 1e-4 and abs(row[6] - r[2]) < 1e-4
        assert abs(row[2] - ax) < 1e-4 and abs(row[3] - ay) < 1e-4, (row, ax, ay)
        assert abs(row[1] - math.hypot(ax - r[1], ay - r[2])) < 1e-4
    rmse = math.sqrt(sum(row[1] ** 2 for row in rows) / n)
    assert 0.01 < rmse < 0.05, rmse
    assert f"ATE: RMSE {rmse:.4f} m" in proc.stdout, (rmse, proc.stdout)


def test_ros2_bag_directories_and_sqlite3_bags_map_as_the_ros1_bag(data, mapwright, info, tmp_path):
    """The laser bag as rosbags writes it for ROS 2, in sqlite3 storage (a
    directory, and its .db3 alone) and in MCAP storage split over two files
    (the split written here with the `mcap` package), reads with the ROS 1
    bag's counts and maps to its trajectory, byte for byte."""
    from mcap.writer import Writer as McapWriter

    src = data / "ros1-ccny-laser-scan-matcher-demo/demo.bag"
    db3_dir = tmp_path / "db3"
    subprocess.run([ROSBAGS_CONVERT, "--src", str(src), "--dst", str(db3_dir),
                    "--dst-storage", "sqlite3"], check=True)
    split = tmp_path / "split"
    split.mkdir()
    (split / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    with open(data / "ros2-mcap-ccny-demo/demo.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    # Index 10 after index 2: by the number rosbag2 appends, not by name.
    for name, part in [("split_2.mcap", messages[:200]), ("split_10.mcap", messages[200:])]:
        with open(split / name, "wb") as out:
            w = McapWriter(out)
            w.start(profile="ros2")
            ids = {}
            for schema, channel, message in part:
                if channel.id not in ids:
                    sid = w.register_schema(schema.name, schema.encoding, schema.data)
                    ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid)
                w.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
            w.finish()
    assert len(summary.channels) == 1 and len(messages) == 360

    original = info(src)
    mapwright("run", src, "--out", tmp_path / "bag")
    expected = (tmp_path / "bag" / "trajectory.tum").read_bytes()
    for path, fmt in [(db3_dir, "rosbag2_sqlite"), (next(db3_dir.glob("*.db3")), "rosbag2_sqlite"),
                      (split, "mcap")]:
        got = info(path)
        assert got["format"] == fmt, path
        assert got["by_topic"]["/scan"]["count"] == original["by_topic"]["/scan"]["count"] == 360
        mapwright("run", path, "--out", tmp_path / "out")
        assert (tmp_path / "out" / "trajectory.tum").read_bytes() == expected, path


def test_odometry_from_tf_maps_as_the_odometry_topic(tf_odometry_sample, mapwright, info, tmp_path):
    """A bag as slam_toolbox takes it: no odometry topic, the wheel odometry
    only as /tf's odom → base_footprint (among other transforms), and the
    laser mounted through a chain of static transforms. It maps as the same
    log with its /odom topic, to 1e-6 m and rad, and `fuse` fuses it; with
    `tf_odometry` off neither has odometry."""
    with_odom, tf_only, _ = tf_odometry_sample
    streams = info(tf_only)["by_topic"]
    assert sorted(streams) == ["/scan", "/tf", "/tf_static"], sorted(streams)
    # `info` lists the frames each transforms stream links, as written.
    assert streams["/tf"]["frames"] == ["base_link → left_wheel", "odom → base_footprint"]
    assert streams["/tf_static"]["frames"] == ["base_footprint → base_link", "base_link → laser"]

    def trajectory(log, *config):
        run = tmp_path / f"run-{log.stem}-{len(config)}"
        args = ["run", log, "--out", run]
        if config:
            (tmp_path / "c.toml").write_text("\n".join(config) + "\n")
            args += ["--config", tmp_path / "c.toml"]
        proc = mapwright(*args)
        lines = (run / "trajectory.tum").read_text().split("\n")
        return [list(map(float, l.split())) for l in lines if l], proc.stderr

    expected, _ = trajectory(with_odom)
    got, warnings = trajectory(tf_only)
    assert "warning" not in warnings, warnings
    # What each run says its odometry was.
    used = [json.loads((tmp_path / f"run-{n}-0" / "summary.json").read_text())["odometry"]
            for n in ("odom", "tf")]
    odom_count = sum(1 for m in mcap_messages(with_odom) if m[0] == "/odom")
    assert used[0] == {"topic_messages": odom_count, "scan_poses": 0, "tf_transforms": 0,
                       "tf_frames": None}, used[0]
    assert used[1] == {"topic_messages": 0, "scan_poses": 0, "tf_transforms": odom_count,
                       "tf_frames": "odom → base_footprint"}, used[1]
    assert len(got) == len(expected) > 600
    worst = max(abs(a - b) for g, e in zip(got, expected) for a, b in zip(g, e))
    assert worst < 1e-6, worst
    # `fuse` takes it too: a fused pose per odometry transform (the /odom
    # messages' twist, which the transforms lack, makes the two estimates
    # differ a little), and none with `tf_odometry` off.
    mapwright("fuse", tf_only, "--filter", "aukf", "--out", tmp_path / "fused.tum")
    assert (tmp_path / "fused.tum").read_text().count("\n") == odom_count > 1800
    (tmp_path / "off.toml").write_text("[input]\ntf_odometry = false\n")
    off = mapwright("fuse", tf_only, "--config", tmp_path / "off.toml", check=False)
    assert off.returncode != 0 and "no wheel odometry" in off.stderr, off.stderr
    without, _ = trajectory(tf_only, "[input]", "tf_odometry = false")
    differ = len(without) != len(expected) or max(
        abs(a - b) for g, e in zip(without, expected) for a, b in zip(g, e)) > 1e-3
    assert differ, "the run without /tf odometry mapped the same"
    none = json.loads((tmp_path / "run-tf-2" / "summary.json").read_text())["odometry"]
    assert none == {"topic_messages": 0, "scan_poses": 0, "tf_transforms": 0, "tf_frames": None}


def test_a_laser_hung_upside_down_maps_as_one_upright(tf_odometry_sample, data, mapwright, tmp_path):
    """The same bag with its laser rolled over (its z axis down, the scans
    mirrored, as such a laser sees the plane) maps as well as the upright
    one against the ACES ground truth inside the sample's 300 s (taken as
    unmirrored, the map was 14 m off). The beams' angles differ from the
    upright's by float rounding (1e-7 rad), enough to move the run's
    discrete choices: the two trajectories are 5 cm apart, RMS."""
    _, upright, upside_down = tf_odometry_sample
    relations = data / "aces" / "aces.relations"
    errors = []
    for log in (upright, upside_down):
        mapwright("run", log, "--out", tmp_path / log.stem)
        scans = tmp_path / log.stem / "scans.tum"
        errors.append(json.loads(mapwright("eval", scans, "--relations", relations, "--json").stdout))
    for e in errors:
        assert e["relations"] == 290 and e["trans_abs_mean_m"] < 0.040 and e["rot_abs_mean_deg"] < 0.45, e
    apart = json.loads(mapwright("eval", tmp_path / "upside-down" / "scans.tum", "--reference",
                                 tmp_path / "tf" / "scans.tum", "--json").stdout)
    assert apart["matched"] == 1852 and apart["ate_rmse_m"] < 0.15, apart


def test_a_namespaced_robots_transforms_read_as_the_plain_ones(tf_odometry_sample, mapwright, tmp_path):
    """The TF-odometry bag with its laser mounted 0.2 m behind the centre, written twice:
    as it is, and with every topic under /robot1 (/robot1/tf_static,
    /robot1/tf, /robot1/scan). The namespaced static transforms are still
    the laser's mounting (read as dynamic ones, the laser had sat at the
    robot's centre), so the maps are the same, byte for byte."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    _, plain, _ = tf_odometry_sample
    logs = {"": tmp_path / "plain.mcap", "/robot1": tmp_path / "robot1.mcap"}
    for prefix, path in logs.items():
        with open(plain, "rb") as src, open(path, "wb") as out:
            writer = Ros2Writer(out)
            schemas = {}
            for schema, channel, message, decoded in make_reader(
                    src, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                if schema.name not in schemas:
                    schemas[schema.name] = writer.register_msgdef(schema.name, schema.data.decode())
                if channel.topic == "/tf_static":
                    for t in decoded.transforms:
                        if t.child_frame_id == "laser":
                            # base_link is turned +90°: 0.2 m behind the robot's centre.
                            t.transform.translation.y += 0.2
                t = message.log_time
                writer.write_message(prefix + channel.topic, schemas[schema.name], decoded, t, t)
            writer.finish()
    for path in logs.values():
        mapwright("run", path, "--out", tmp_path / path.stem)
    runs = [(tmp_path / p.stem / "trajectory.tum").read_bytes() for p in logs.values()]
    assert runs[0] == runs[1]
    used = json.loads((tmp_path / "robot1" / "summary.json").read_text())["odometry"]
    assert used["tf_frames"] == "odom → base_footprint", used

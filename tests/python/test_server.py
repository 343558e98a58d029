"""`mapwright serve` end to end over real HTTP on 127.0.0.1: sessions,
streaming upload, downloads, access control, bad input, restart.

Plain `http.client` from the standard library, so these need nothing new.
"""

import gzip
import http.client
import json
import math
import os
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "assets" / "sample" / "aces-first-300s.clf.gz"
TOKEN = "test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


class Server:
    """A `mapwright serve` process on a free port."""

    def __init__(self, data_dir, *extra):
        binary = os.environ.get("MAPWRIGHT_BIN", str(REPO / "target" / "debug" / "mapwright"))
        self.proc = subprocess.Popen(
            [binary, "serve", "--addr", "127.0.0.1:0", "--data", str(data_dir),
             "--token", TOKEN, *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        assert "serving on http://" in line, line + self.proc.stderr.read()
        hostport = line.split("http://")[1].strip().rstrip("/")
        self.host, port = hostport.split(":")
        self.port = int(port)

    def conn(self):
        return http.client.HTTPConnection(self.host, self.port, timeout=60)

    def request(self, method, path, body=None, headers=None):
        c = self.conn()
        c.request(method, path, body=body, headers=headers or {})
        r = c.getresponse()
        data = r.read()
        c.close()
        return r.status, data

    def json(self, method, path, body=None, headers=None):
        h = {"Content-Type": "application/json", **(headers or {})}
        status, data = self.request(method, path, json.dumps(body) if body is not None else None, h)
        return status, json.loads(data) if data else None

    def create(self, name="test"):
        status, body = self.json("POST", "/api/sessions", {"name": name}, AUTH)
        assert status == 201, body
        return body["id"]

    def wait(self, sid, states=("finished", "failed"), timeout=180):
        deadline = time.time() + timeout
        while time.time() < deadline:
            _, s = self.json("GET", f"/api/sessions/{sid}")
            if s["state"] in states:
                return s
            time.sleep(0.3)
        raise AssertionError(f"session {sid} still {s['state']} after {timeout} s")

    def stop(self):
        self.proc.terminate()
        self.proc.wait(timeout=10)

    def kill(self):
        self.proc.kill()
        self.proc.wait(timeout=10)


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path / "data")
    yield s
    s.stop()


def chunks(data, size=16384, pause_after=None, pause_s=0.0):
    """The bytes in chunks (a chunked upload); optionally pausing midway."""
    for i in range(0, len(data), size):
        if pause_after is not None and i >= pause_after:
            time.sleep(pause_s)
            pause_after = None
        yield data[i:i + size]


def test_upload_streams_into_the_engine_and_results_match_the_cli(server, mapwright, tmp_path):
    sid = server.create("aces sample")
    data = SAMPLE.read_bytes()
    # A chunked upload that pauses halfway: the engine must be running on
    # the first half before the second arrives.
    c = server.conn()
    c.putrequest("PUT", f"/api/sessions/{sid}/log")
    c.putheader("Authorization", AUTH["Authorization"])
    c.putheader("Transfer-Encoding", "chunked")
    c.endheaders()
    half = len(data) // 2
    for i in range(0, half, 16384):
        piece = data[i:min(i + 16384, half)]
        c.send(b"%x\r\n%s\r\n" % (len(piece), piece))
    deadline = time.time() + 60
    while True:
        _, s = server.json("GET", f"/api/sessions/{sid}")
        if s["state"] == "running" and (s["progress"] or {}).get("scans", 0) > 0:
            break
        assert time.time() < deadline, s
        time.sleep(0.2)
    assert s["progress"]["bytes_read"] <= half
    # While it runs, the map and trajectory so far are downloadable.
    deadline = time.time() + 60
    while (live := server.request("GET", f"/api/sessions/{sid}/map.png"))[0] != 200:
        assert time.time() < deadline, live
        time.sleep(0.2)
    assert live[1].startswith(b"\x89PNG")
    status, live_tum = server.request("GET", f"/api/sessions/{sid}/trajectory.tum")
    assert status == 200 and live_tum.count(b"\n") > 0
    status, _ = server.request("GET", f"/api/sessions/{sid}/summary.json")
    assert status == 404  # written at the end
    for i in range(half, len(data), 16384):
        piece = data[i:i + 16384]
        c.send(b"%x\r\n%s\r\n" % (len(piece), piece))
    c.send(b"0\r\n\r\n")
    r = c.getresponse()
    assert r.status == 202, r.read()
    assert json.loads(r.read())["bytes"] == len(data)

    s = server.wait(sid)
    assert s["state"] == "finished", s
    assert s["progress"]["percent"] == 100.0
    assert s["summary"]["scans"] == 1852

    # The same trajectory as `mapwright run` on the same log (the engine is
    # deterministic), and a map whose PGM matches its YAML.
    out = tmp_path / "cli"
    mapwright("run", SAMPLE, "--out", out, "--quiet")
    status, tum = server.request("GET", f"/api/sessions/{sid}/trajectory.tum")
    assert status == 200
    assert tum.decode() == (out / "trajectory.tum").read_text()
    assert live_tum.count(b"\n") < tum.count(b"\n")
    status, scans = server.request("GET", f"/api/sessions/{sid}/scans.tum")
    assert status == 200 and scans.decode() == (out / "scans.tum").read_text()
    assert scans.count(b"\n") == 1852  # every scan of the sample matched
    status, graph = server.request("GET", f"/api/sessions/{sid}/graph.g2o")
    assert status == 200 and graph.decode() == (out / "graph.g2o").read_text()
    # The map entropy of the session, of `run` and of `eval --log`, which
    # reads the log itself and the poses as scans.tum rounds them: one figure.
    cli = json.loads((out / "summary.json").read_text())["map_entropy"]
    assert s["summary"]["map_entropy"] == cli, (s["summary"], cli)
    scored = json.loads(mapwright("eval", out / "scans.tum", "--log", SAMPLE, "--json").stdout)
    e = scored["map_entropy"]["estimate"]
    assert (e["points"], e["scored"]) == (cli["points"], cli["scored"]), (e, cli)
    assert abs(e["mean_entropy"] - cli["mean_entropy"]) < 1e-5, (e, cli)
    assert cli["points"] > 300_000 and -3 < cli["mean_entropy"] < -2
    assert s["progress"]["map_entropy"] == cli["mean_entropy"]
    # Likewise the wall-heading spread.
    walls = json.loads((out / "summary.json").read_text())["wall_heading"]
    assert s["summary"]["wall_heading"] == walls, (s["summary"], walls)
    w = scored["wall_heading"]["estimate"]
    assert w["scans"] == walls["scans"] == 1852 and abs(w["spread_deg"] - walls["spread_deg"]) < 1e-6, (w, walls)
    assert s["progress"]["wall_heading_deg"] == walls["spread_deg"]
    # The windows behind the figure, for the web app's plot: one per
    # window counted, in time order, as `run` wrote them. The session has
    # them; the polled list leaves them out (a few KiB a run).
    windows = json.loads((out / "summary.json").read_text())["wall_windows"]
    assert s["summary"]["wall_windows"] == windows
    listed = [r for r in server.json("GET", "/api/sessions")[1]["sessions"] if r["id"] == sid]
    assert len(listed) == 1 and "wall_windows" not in listed[0]["summary"], listed
    assert "wall_windows" not in listed[0]["progress"]
    assert {**listed[0]["summary"], "wall_windows": windows} == s["summary"]
    assert len(windows) == walls["windows"] > 5
    assert all(a["start_ns"] < b["start_ns"] for a, b in zip(windows, windows[1:]))
    total = sum(w["wall_m"] for w in windows)
    mean = sum(w["wall_m"] * w["offset_deg"] for w in windows) / total
    spread = math.sqrt(sum(w["wall_m"] * (w["offset_deg"] - mean) ** 2 for w in windows) / total)
    assert abs(spread - walls["spread_deg"]) < 1e-9, (spread, walls)
    status, pgm = server.request("GET", f"/api/sessions/{sid}/map.pgm")
    assert status == 200 and pgm.startswith(b"P5\n")
    width, height = map(int, pgm.split(b"\n")[2].split())
    assert len(pgm) - pgm.index(b"255\n") - 4 == width * height
    status, yaml = server.request("GET", f"/api/sessions/{sid}/map.yaml")
    assert status == 200 and b"resolution: 0.05" in yaml
    status, png = server.request("GET", f"/api/sessions/{sid}/map.png")
    assert status == 200 and png.startswith(b"\x89PNG")
    status, subs = server.json("GET", f"/api/sessions/{sid}/submaps")
    assert status == 200 and [m["id"] for m in subs["submaps"]] == list(range(8))
    assert all(m["finished"] for m in subs["submaps"])
    status, png = server.request("GET", subs["submaps"][3]["png"])
    assert status == 200 and png.startswith(b"\x89PNG")
    # PNG IHDR: width and height as the listing says.
    assert int.from_bytes(png[16:20], "big") == subs["submaps"][3]["width"]
    assert int.from_bytes(png[20:24], "big") == subs["submaps"][3]["height"]
    assert server.request("GET", f"/api/sessions/{sid}/submaps/99.png")[0] == 404
    assert server.request("GET", f"/api/sessions/{sid}/submaps/x.png")[0] == 404


def test_writes_need_the_token_and_ids_cannot_escape(server):
    status, body = server.json("POST", "/api/sessions", {"name": "x"})
    assert status == 401 and "Bearer" in body["error"]
    status, _ = server.json("POST", "/api/sessions", {"name": "x"},
                            {"Authorization": "Bearer wrong"})
    assert status == 401
    sid = server.create()
    status, _ = server.request("PUT", f"/api/sessions/{sid}/log", b"x")
    assert status == 401
    status, _ = server.request("DELETE", f"/api/sessions/{sid}")
    assert status == 401
    # Reads are open unless --private.
    status, body = server.json("GET", "/api/sessions")
    assert status == 200 and [s["id"] for s in body["sessions"]] == [sid]
    for path in [f"/api/sessions/..%2f..%2f{sid}", "/api/sessions/../../etc/passwd",
                 f"/api/sessions/{sid}/..%2fmapwright.sqlite", f"/api/sessions/{sid}/config"]:
        status, _ = server.request("GET", path)
        assert status == 404, path
    # The stored log is not a download (405: the route only takes PUT).
    assert server.request("GET", f"/api/sessions/{sid}/log")[0] == 405
    status, body = server.json("POST", "/api/sessions", {"name": "x", "mode": "bogus"}, AUTH)
    assert status == 422 and "bogus" in body["error"]
    status, body = server.json("POST", "/api/sessions", {"name": "x", "config": "[local]\nbogus = 1\n"}, AUTH)
    assert status == 422 and "bogus" in body["error"]
    status, _ = server.request("DELETE", f"/api/sessions/{sid}", headers=AUTH)
    assert status == 204
    status, _ = server.request("GET", f"/api/sessions/{sid}")
    assert status == 404


def test_bad_logs_fail_cleanly_and_other_sessions_carry_on(server):
    good = server.create("good")
    bad = server.create("bad")
    truncated = server.create("truncated")
    status, _ = server.request("PUT", f"/api/sessions/{bad}/log", b"\x00garbage" * 1000, AUTH)
    assert status == 202
    mcap = (REPO.parent / "shared" / "data" / "ros2-mcap-ccny-demo" / "demo.mcap").read_bytes()
    status, _ = server.request("PUT", f"/api/sessions/{truncated}/log", mcap[: len(mcap) // 3], AUTH)
    assert status == 202
    status, _ = server.request("PUT", f"/api/sessions/{good}/log", SAMPLE.read_bytes(), AUTH)
    assert status == 202
    s = server.wait(bad)
    assert s["state"] == "failed" and "not a supported log" in s["error"], s
    s = server.wait(truncated)
    assert s["state"] == "failed" and s["error"], s
    s = server.wait(good)
    assert s["state"] == "finished", s
    # A second upload into the same session is refused.
    status, _ = server.request("PUT", f"/api/sessions/{good}/log", b"x", AUTH)
    assert status == 409


def test_an_uploaded_sqlite3_bag_maps_as_the_cli_maps_it(server, mapwright, data, tmp_path):
    """A rosbag2 .db3 (ROS 2 Humble's default storage, written here by
    rosbags) cannot be read as a stream: the server stores the upload whole,
    then reads it from the file, and reruns it from there."""
    from test_logs import ROSBAGS_CONVERT

    subprocess.run([ROSBAGS_CONVERT, "--src", str(data / "ros1-ccny-laser-scan-matcher-demo/demo.bag"),
                    "--dst", str(tmp_path / "bag"), "--dst-storage", "sqlite3"], check=True)
    db3 = next((tmp_path / "bag").glob("*.db3"))
    mapwright("run", db3, "--out", tmp_path / "cli")
    expected = (tmp_path / "cli" / "trajectory.tum").read_bytes()
    sid = server.create("humble bag")
    status, _ = server.request("PUT", f"/api/sessions/{sid}/log", db3.read_bytes(), AUTH)
    assert status == 202
    s = server.wait(sid)
    assert s["state"] == "finished", s
    assert s["summary"]["scans"] == 360 and s["progress"]["percent"] > 99, s
    assert server.request("GET", f"/api/sessions/{sid}/trajectory.tum")[1] == expected
    status, _ = server.json("POST", f"/api/sessions/{sid}/rerun", None, AUTH)
    assert status == 202 and server.wait(sid)["state"] == "finished"
    assert server.request("GET", f"/api/sessions/{sid}/trajectory.tum")[1] == expected

    # Cut short (a dropped connection, a full disk): the session fails saying
    # where the file broke, and the finished one keeps its results.
    cut = server.create("cut humble bag")
    half = db3.read_bytes()[: db3.stat().st_size // 2]
    status, _ = server.request("PUT", f"/api/sessions/{cut}/log", half, AUTH)
    assert status == 202
    s = server.wait(cut)
    assert s["state"] == "failed" and "malformed" in s["error"], s
    assert server.request("GET", f"/api/sessions/{sid}/trajectory.tum")[1] == expected


def jumped_sample(scans=600, after=300, jump_m=1000.0):
    """The sample's first `scans` scans, every pose after the `after`th (the
    robot's and the odometry's) moved `jump_m` along x: an odometry reset."""
    out, n = [], 0
    for line in gzip.decompress(SAMPLE.read_bytes()).decode().splitlines():
        f = line.split()
        if f and f[0] == "FLASER":
            n += 1
            if n > scans:
                break
            if n > after:
                k = int(f[1])
                for i in (2 + k, 2 + k + 3):
                    f[i] = repr(float(f[i]) + jump_m)
        elif f and f[0] == "ODOM" and n > after:
            f[1] = repr(float(f[1]) + jump_m)
        out.append(" ".join(f))
    return ("\n".join(out) + "\n").encode()


def two_laser_sample(scans=300):
    """The sample's first `scans` scans, each again as a rear laser's."""
    out, n = [], 0
    for line in gzip.decompress(SAMPLE.read_bytes()).decode().splitlines():
        if line.startswith("FLASER"):
            n += 1
            if n > scans:
                break
            out += [line, "RLASER" + line[len("FLASER"):]]
        else:
            out.append(line)
    return ("\n".join(out) + "\n").encode()


def test_a_rerun_takes_a_new_config_and_mode_and_a_bad_one_changes_nothing(server):
    """A log with two lasers maps the first and says so; rerun with the
    other named in a new config, it maps that one without the warning; a
    config the engine cannot use is refused and the session keeps its own;
    a new mode alone keeps the config."""
    sid = server.create("two lasers")
    server.request("PUT", f"/api/sessions/{sid}/log", two_laser_sample(), AUTH)
    s = server.wait(sid)
    assert s["state"] == "finished" and s["mode"] == "baseline", s
    assert s["warnings"] == [
        "the log has more than one scan stream: 'FLASER' is used, 'RLASER' is not "
        "(set `scan_topic` under [input] in the config to choose)"], s["warnings"]

    rear = '[input]\nscan_topic = "RLASER"\n'
    status, _ = server.json("POST", f"/api/sessions/{sid}/rerun", {"config": rear}, AUTH)
    assert status == 202
    s = server.wait(sid)
    assert s["state"] == "finished" and s["mode"] == "baseline" and s["warnings"] == [], s
    config = server.request("GET", f"/api/sessions/{sid}/config.toml")[1].decode()
    assert 'scan_topic = "RLASER"' in config, config

    for bad in ({"config": "[input]\nscan_topik = 1\n"}, {"mode": "fastest"},
                {"config": rear, "colour": "red"}):
        status, body = server.json("POST", f"/api/sessions/{sid}/rerun", bad, AUTH)
        assert status == 422, (bad, status, body)
    status, _ = server.request("POST", f"/api/sessions/{sid}/rerun", b"{not json", AUTH)
    assert status == 422
    # Nothing was changed or started by the refusals.
    _, s = server.json("GET", f"/api/sessions/{sid}")
    assert s["state"] == "finished" and s["mode"] == "baseline", s

    status, _ = server.json("POST", f"/api/sessions/{sid}/rerun", {"mode": "improved"}, AUTH)
    assert status == 202
    s = server.wait(sid)
    assert s["state"] == "finished" and s["mode"] == "improved" and s["warnings"] == [], s
    config = server.request("GET", f"/api/sessions/{sid}/config.toml")[1].decode()
    assert 'scan_topic = "RLASER"' in config and 'mode = "improved"' in config, config


def test_a_runs_warnings_are_the_sessions_and_a_rerun_replaces_them(server):
    """The engine's warnings reach the session (in the list the web app
    polls, and one session's GET): here the scans it skipped after the pose
    jumped 1 km, which had crashed the run. A rerun shows its own only."""
    sid = server.create("jumped")
    status, _ = server.request("PUT", f"/api/sessions/{sid}/log", jumped_sample(), AUTH)
    assert status == 202
    s = server.wait(sid)
    assert s["state"] == "finished", s
    assert s["warnings"] and all("the pose jumped" in w for w in s["warnings"]), s["warnings"]
    assert s["warnings"][-1].startswith("256 scans were skipped"), s["warnings"]
    _, listed = server.json("GET", "/api/sessions")
    assert [r["warnings"] for r in listed["sessions"] if r["id"] == sid] == [s["warnings"]]
    status, _ = server.json("POST", f"/api/sessions/{sid}/rerun", None, AUTH)
    assert status == 202
    again = server.wait(sid)
    assert again["state"] == "finished" and again["warnings"] == s["warnings"], again
    # A clean log has none.
    clean = server.create("clean")
    server.request("PUT", f"/api/sessions/{clean}/log", jumped_sample(jump_m=0.0), AUTH)
    assert server.wait(clean)["warnings"] == []


def test_upload_limit_answers_413(tmp_path):
    s = Server(tmp_path / "data", "--max-upload-bytes", "100000")
    try:
        sid = s.create()
        status, body = s.request("PUT", f"/api/sessions/{sid}/log", SAMPLE.read_bytes(), AUTH)
        assert status == 413, body
        # Chunked, with no length declared: cut off at the limit.
        sid = s.create()
        # (http.client sends an iterable body chunked when no length is given.)
        status, body = s.request("PUT", f"/api/sessions/{sid}/log", chunks(SAMPLE.read_bytes()), AUTH)
        assert status == 413, body
    finally:
        s.stop()


def test_a_run_cut_by_a_restart_is_interrupted_and_reruns(tmp_path):
    data_dir = tmp_path / "data"
    s = Server(data_dir)
    done = s.create("done")
    s.request("PUT", f"/api/sessions/{done}/log", SAMPLE.read_bytes(), AUTH)
    s.wait(done)
    status, tum_before = s.request("GET", f"/api/sessions/{done}/trajectory.tum")
    assert status == 200
    # A second session whose upload stalls halfway: running, waiting for data.
    cut = s.create("cut")
    c = s.conn()
    c.putrequest("PUT", f"/api/sessions/{cut}/log")
    c.putheader("Authorization", AUTH["Authorization"])
    c.putheader("Transfer-Encoding", "chunked")
    c.endheaders()
    piece = SAMPLE.read_bytes()[:100000]
    c.send(b"%x\r\n%s\r\n" % (len(piece), piece))
    deadline = time.time() + 60
    while s.json("GET", f"/api/sessions/{cut}")[1]["state"] != "running":
        assert time.time() < deadline
        time.sleep(0.2)
    s.kill()

    s = Server(data_dir)
    try:
        _, sessions = s.json("GET", "/api/sessions")
        states = {x["id"]: x["state"] for x in sessions["sessions"]}
        assert states == {done: "finished", cut: "interrupted"}
        status, tum_after = s.request("GET", f"/api/sessions/{done}/trajectory.tum")
        assert status == 200 and tum_after == tum_before
        # The cut session never stored a whole log: rerun says so.
        status, body = s.json("POST", f"/api/sessions/{cut}/rerun", None, AUTH)
        assert status == 409, body
        # The finished one reruns from its stored log to the same result.
        status, _ = s.json("POST", f"/api/sessions/{done}/rerun", None, AUTH)
        assert status == 202
        assert s.wait(done)["state"] == "finished"
        assert s.request("GET", f"/api/sessions/{done}/trajectory.tum")[1] == tum_before
    finally:
        s.stop()


def test_a_streamed_robot_log_maps_like_an_upload(server, mapwright, tmp_path, data):
    """`mapwright stream` replays the sample over the ingest WebSocket (as
    fast as it can); the session's trajectory meets the same ACES relation
    bar as the engine's own test on this log."""
    url = f"http://{server.host}:{server.port}"
    out = mapwright("stream", SAMPLE, "--to", url, "--rate", "0", "--token", TOKEN).stdout
    sid = out.split("into session ")[1].split()[0]
    s = server.wait(sid)
    assert s["state"] == "finished", s
    assert s["summary"]["scans"] == 1852
    status, tum = server.request("GET", f"/api/sessions/{sid}/trajectory.tum")
    assert status == 200
    (tmp_path / "t.tum").write_bytes(tum)
    e = json.loads(mapwright("eval", tmp_path / "t.tum", "--relations",
                             data / "aces" / "aces.relations", "--json").stdout)
    assert e["relations"] > 250 and e["trans_abs_mean_m"] < 0.06 and e["rot_abs_mean_deg"] < 1.0, e
    # Streaming into a session that has a log is refused.
    status, _ = server.request("GET", f"/api/sessions/{sid}/ingest", headers=AUTH)
    assert status in (400, 409), status
    status, api = server.json("GET", "/api/openapi.json")
    assert status == 200 and "/api/sessions/{id}/ingest" in api["paths"]


def test_sessions_beyond_the_worker_pool_wait_queued(tmp_path):
    s = Server(tmp_path / "data", "--workers", "1")
    try:
        data = SAMPLE.read_bytes()
        a, b = s.create("a"), s.create("b")
        # A starts and stalls halfway through its upload, holding the one worker.
        c = s.conn()
        c.putrequest("PUT", f"/api/sessions/{a}/log")
        c.putheader("Authorization", AUTH["Authorization"])
        c.putheader("Transfer-Encoding", "chunked")
        c.endheaders()
        half = data[: len(data) // 2]
        c.send(b"%x\r\n%s\r\n" % (len(half), half))
        deadline = time.time() + 60
        while s.json("GET", f"/api/sessions/{a}")[1]["state"] != "running":
            assert time.time() < deadline
            time.sleep(0.2)
        status, _ = s.request("PUT", f"/api/sessions/{b}/log", data, AUTH)
        assert status == 202
        time.sleep(1.0)
        assert s.json("GET", f"/api/sessions/{b}")[1]["state"] == "queued"
        rest = data[len(data) // 2:]
        c.send(b"%x\r\n%s\r\n0\r\n\r\n" % (len(rest), rest))
        assert c.getresponse().status == 202
        assert s.wait(a)["state"] == "finished"
        assert s.wait(b)["state"] == "finished"
    finally:
        s.stop()


def test_a_private_server_needs_the_token_for_reads(tmp_path):
    s = Server(tmp_path / "data", "--private")
    try:
        sid = s.create()
        for path in ["/api/sessions", f"/api/sessions/{sid}", f"/api/sessions/{sid}/map.png"]:
            assert s.request("GET", path)[0] == 401, path
        status, body = s.json("GET", "/api/sessions", headers=AUTH)
        assert status == 200 and body["sessions"][0]["id"] == sid
    finally:
        s.stop()

"""swarm-bridge ros2 against an independent rmw_zenoh implementation (zenoh-ros2-sdk), offline.

A batch run's recorded steps are published as the world publishes them (``Truth`` on
``world/truth``); the bridge (a real ``swarm-bridge ros2`` process) republishes them as ROS 2
topics, and the SDK, as a ROS 2 node would, discovers them through the graph tokens and decodes
them with its own type hashes and message definitions.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from agent import protocol as proto
from bridges.ros2 import convert
from tests.conftest import ChildProc
from tests.ros2_peer import sdk_session, wait_for, write_messages_dir

pytestmark = pytest.mark.integration

RUN = "ros2t"


@pytest.fixture(scope="module")
def messages_dir(tmp_path_factory):
    return write_messages_dir(tmp_path_factory.mktemp("msgs"))


@pytest.fixture(scope="module")
def run_frames():
    """A real batch run (8 agents on ch2_sine, 40 ticks, recorded every 4): its frames."""
    from world.engines.batch import run_batch
    from world.scenario import load_scenario

    sc = load_scenario("ch2_sine", ["swarm.n=8", "sim.steps=40", "sim.record_every=4",
                                    "swarm.box_max_m=[20.0, 20.0]"])
    frames = []
    run_batch(sc, observers=[frames.append])
    assert len(frames) >= 10
    return sc, frames


def _truth(f) -> bytes:
    targets = [np.concatenate(tr).tolist() if tr is not None else [] for tr in f.targets]
    return proto.encode(proto.Truth(f.step, f.t_s, list(range(len(f.q))), f.q.tolist(), f.p.tolist(), targets, []))


def _session(endpoint: str) -> zenoh.Session:
    from agent.runtime.transport import make_config

    return zenoh.open(make_config("client", [endpoint]))


def _bridge(endpoint: str, *extra: str) -> ChildProc:
    return ChildProc(sys.executable, "-m", "bridges.cli", "ros2", "--connect", endpoint, "--run", RUN,
                     "--log-level", "WARNING", *extra)


def _stop(proc: ChildProc) -> str:
    proc.pr.send_signal(signal.SIGINT)
    try:
        proc.pr.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.pr.kill()
        proc.pr.wait()
        raise
    time.sleep(0.2)
    return proc.err.decode()


def test_ros2_peer_discovers_topics_and_decodes_poses_equal_to_the_run_truth(router, messages_dir, run_frames, tmp_path):
    import zenoh_ros2_sdk as sdk

    sc, frames = run_frames
    stats = tmp_path / "stats.json"
    br = _bridge(router, "--hz", "1000", "--set", "publish.link_range_m=9.0", "--set", "publish.groups=false",
                 "--stats-out", str(stats))
    pub = _session(router)
    try:
        with sdk_session(router, messages_dir):
            host, port = router.removeprefix("tcp/").rsplit(":", 1)

            def topics():
                got = dict(sdk.get_topic_names_and_types(router_ip=host, router_port=int(port), timeout=1.0))
                want = {"/swarm/poses": "geometry_msgs/msg/PoseArray", "/swarm/markers": "visualization_msgs/msg/MarkerArray",
                        "/tf": "tf2_msgs/msg/TFMessage", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
                        "/goal_pose": "geometry_msgs/msg/PoseStamped"}
                return got if all(want[t] in got.get(t, []) for t in want) else None

            found = wait_for(topics, 90, "the bridge's topics in the ROS graph")
            assert "geometry_msgs/msg/PoseStamped" in found["/goal_pose"]
            info = sdk.get_topic_info("/swarm/poses", router_ip=host, router_port=int(port), timeout=1.0, verbose=True)
            assert [p.node_name for p in info.publishers] == ["swarmsense"]
            assert [p.node_namespace for p in info.publishers] == ["/swarm"]
            # the SDK's own hash of PoseArray (from the .msg text) is the one in the bridge's token
            assert info.publishers[0].type_hash == sdk.utils.get_type_hash(
                "geometry_msgs/msg/PoseArray", (messages_dir / "geometry_msgs/msg/PoseArray.msg").read_text(),
                sdk.utils.load_dependencies_recursive("geometry_msgs/msg/PoseArray",
                                                      (messages_dir / "geometry_msgs/msg/PoseArray.msg").read_text(),
                                                      sdk.get_registry()))

            got: dict[str, list] = {"poses": [], "odom": [], "markers": [], "diag": []}
            lock = threading.Lock()

            def keep(name):
                def cb(msg):
                    with lock:
                        got[name].append(msg)
                return cb

            subs = [sdk.ROS2Subscriber("/swarm/poses", "geometry_msgs/msg/PoseArray", keep("poses"), router_ip=host, router_port=int(port)),
                    sdk.ROS2Subscriber("/swarm/agent3/odom", "nav_msgs/msg/Odometry", keep("odom"), router_ip=host, router_port=int(port)),
                    sdk.ROS2Subscriber("/swarm/markers", "visualization_msgs/msg/MarkerArray", keep("markers"), router_ip=host, router_port=int(port)),
                    sdk.ROS2Subscriber("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", keep("diag"), router_ip=host, router_port=int(port))]
            # the first frame again and again until the whole path (world -> bridge -> SDK) is up
            first = _truth(frames[0])

            def through():
                pub.put(proto.truth_key(RUN), first)
                with lock:
                    return got["poses"] and got["odom"] and got["markers"]
            wait_for(through, 90, "the first frame through the bridge", every_s=0.2)
            with lock:
                for v in got.values():
                    v.clear()
            for f in frames[1:]:  # each frame once its predecessor is out: a live view supersedes frames it is behind on
                pub.put(proto.truth_key(RUN), _truth(f))

                def out(f=f):
                    with lock:
                        return all(got[k] and round(convert.time_s(got[k][-1].header.stamp if k != "markers" else
                                                                   got[k][-1].markers[0].header.stamp), 9) == round(f.t_s, 9)
                                   for k in ("poses", "odom", "markers"))
                wait_for(out, 90, f"frame t = {f.t_s} through the bridge")
            for s in subs:
                s.close()
    finally:
        pub.close()
        err = _stop(br)
    assert br.pr.returncode == 0, err
    by_t = {round(f.t_s, 9): f for f in frames}  # frame 0 may still be in flight after the clear
    stamps = [round(convert.time_s(pa.header.stamp), 9) for pa in got["poses"] if pa.header.stamp.nanosec or pa.header.stamp.sec]
    assert sorted(stamps) == sorted(round(f.t_s, 9) for f in frames[1:])  # each frame once, none merged or lost
    for pa in got["poses"]:
        f = by_t[round(convert.time_s(pa.header.stamp), 9)]
        assert pa.header.frame_id == "world"
        q = np.array([[p.position.x, p.position.y, p.position.z] for p in pa.poses])
        np.testing.assert_array_equal(q[:, :2], f.q)      # float64 end to end: equal, not close
        np.testing.assert_array_equal(q[:, 2], 0.0)
        assert all(p.orientation.w == 1.0 for p in pa.poses)
    for od in got["odom"]:
        f = by_t[round(convert.time_s(od.header.stamp), 9)]
        assert od.child_frame_id == "agent3"
        assert [od.pose.pose.position.x, od.pose.pose.position.y] == f.q[3].tolist()
        assert [od.twist.twist.linear.x, od.twist.twist.linear.y] == f.p[3].tolist()
    for ma in got["markers"]:
        f = by_t[round(convert.time_s(ma.markers[0].header.stamp), 9)]
        m = {(k.ns, k.id): k for k in ma.markers}
        np.testing.assert_array_equal([[p.x, p.y] for p in m["agents", 0].points], f.q)
        np.testing.assert_allclose([m["com", 0].pose.position.x, m["com", 0].pose.position.y], f.q.mean(axis=0), rtol=0, atol=1e-12)
        pairs = {tuple(sorted((int(np.argmin(np.linalg.norm(f.q - [a.x, a.y], axis=1))),
                               int(np.argmin(np.linalg.norm(f.q - [b.x, b.y], axis=1))))))
                 for a, b in zip(m["links", 0].points[::2], m["links", 0].points[1::2])}
        d = np.linalg.norm(f.q[:, None] - f.q[None], axis=2)
        assert pairs == {(i, j) for i in range(len(f.q)) for j in range(i + 1, len(f.q)) if d[i, j] < 9.0}
        tq = f.targets[0][0]
        assert [m["targets", 0].pose.position.x, m["targets", 0].pose.position.y] == tq.tolist()
    assert got["diag"] and {kv.key for kv in got["diag"][-1].status[0].values} >= {"agents", "com_x_m", "com_error_m"}
    summary = json.loads(stats.read_text())
    assert summary["counts"]["published"] >= len(frames)
    assert "swarm-bridge ros2:" in err and "snapshots" in err


def test_ros2_bad_input_from_the_ros_side_is_counted_and_dropped_never_a_crash(router, tmp_path):
    """On the bridge's /goal_pose: another type, a Humble key (no type hash), another hash, fuzzed
    CDR; a publisher on a topic the bridge does not read; then a good goal still goes through."""
    from bridges.ros2 import wire

    stats = tmp_path / "stats.json"
    br = _bridge(router, "--set", "publish.source='none'", "--stats-out", str(stats))
    s = _session(router)
    got: list[proto.TargetPose] = []
    sub = s.declare_subscriber(proto.target_key(RUN, 0),
                               lambda smp: got.append(proto.decode("target", smp.payload.to_bytes(), dim=2)))
    try:
        # the bridge reads /goal_pose once its subscription token is in the graph (declared after the subscriber)
        wait_for(lambda: any("/MS/" in str(r.ok.key_expr) and "%goal_pose/" in str(r.ok.key_expr)
                             for r in s.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok is not None),
                 90, "the bridge's /goal_pose subscription token")
        pt = "geometry_msgs/msg/PoseStamped"
        T = wire.store().types
        good = T[pt](header=T["std_msgs/msg/Header"](stamp=convert.stamp(0.0), frame_id="world"),
                     pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=7.0, y=-2.0, z=0.0),
                                                      orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        payload = wire.encode(good, pt)
        att = wire.attachment(1, 0, bytes(16))
        string = wire.encode(T["std_msgs/msg/String"](data="hello"), "std_msgs/msg/String")
        s.put(wire.data_key(0, "/goal_pose", "std_msgs/msg/String"), string, attachment=att)           # unknown_type
        s.put(f"0/goal_pose/{wire.dds_type(pt)}/{wire.HUMBLE_HASH}", payload, attachment=att)          # humble
        s.put(f"0/goal_pose/{wire.dds_type(pt)}/RIHS01_{'0' * 64}", payload, attachment=att)           # wrong_hash
        rng = np.random.default_rng(23)
        key = wire.data_key(0, "/goal_pose", pt)
        fuzzed = 0
        for k in range(400):
            b = bytearray(payload)
            for _ in range(int(rng.integers(1, 6))):
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
            if k % 3 == 0:
                b = b[: int(rng.integers(len(b)))]
            s.put(key, bytes(b), attachment=att)
            fuzzed += 1
        s.put(wire.data_key(0, "/goal_pose", pt), b"\x00\x01\x00\x00", attachment=att)                # malformed
        tok = s.liveliness().declare_token(wire.endpoint_token(0, "f" * 32, 0, 5, "MP", "/", "clicker", "/swarm/goal", pt))
        hum = s.liveliness().declare_token(f"@ros2_lv/0/{'e' * 32}/0/6/MP/%/%/old/%goal_pose/{wire.dds_type(pt)}/"
                                           f"{wire.HUMBLE_HASH}/::,10:,:,:,,")
        # then a good one: the bridge still works and sends it as the target
        wait_for(lambda: (s.put(key, payload, attachment=att), any(g is not None and g.pos_m == [7.0, -2.0] for g in got))[1],
                 60, "the good goal as target/0", every_s=0.5)
        tok.undeclare()
        hum.undeclare()
    finally:
        sub.undeclare()
        s.close()
        err = _stop(br)
    assert br.pr.returncode == 0, err
    assert "Traceback" not in err
    d = json.loads(stats.read_text())["ros_dropped"]
    for reason in ("unknown_type", "humble", "wrong_hash", "malformed"):
        assert d.get(f"/goal_pose:{reason}", 0) >= 1, (reason, d)
    assert d.get("/swarm/goal:unknown_topic") == 1 and d.get("/goal_pose:humble_peer") == 1
    accepted = json.loads(stats.read_text())["ros_received"].get("/goal_pose", 0)
    assert sum(v for k, v in d.items() if k.startswith("/goal_pose:") and k != "/goal_pose:humble_peer") + accepted >= fuzzed + 4
    assert "use ROS 2 Jazzy or later" in err and "/swarm/goal" in err
    assert all(g is None or (len(g.pos_m) == 2 and all(math.isfinite(c) for c in g.pos_m)) for g in got)


def test_ros2_bridge_interrupted_while_waiting_for_a_router_ends_in_one_line():
    from tests.conftest import free_port

    br = ChildProc(sys.executable, "-m", "bridges.cli", "ros2", "--connect", f"tcp/127.0.0.1:{free_port()}")
    wait_for(lambda: b"retrying" in br.err, 120, "the bridge waiting for a router")
    err = _stop(br)
    assert br.pr.returncode == 130
    assert err.strip().splitlines()[-1] == "swarm-bridge ros2: interrupted before reaching the router; nothing published"
    assert "Traceback" not in err


def test_ros2_live_processes_run_in_rviz_terms_equals_the_batch_engine(router, messages_dir, tmp_path):
    """docs/ros2.md's recipe on one machine: swarm-world and swarm-agent processes (lockstep) and
    swarm-bridge ros2 on one router. The bridge is a live view: a Truth that comes before the last
    one went out is superseded by the newer one (counted), and the run's last step always goes
    out. Every PoseArray the SDK receives equals the batch engine's positions at its stamp (the
    engines agree to the bit)."""
    import zenoh_ros2_sdk as sdk

    from world.engines.batch import run_batch
    from world.scenario import load_scenario

    sets = ["swarm.n=5", "sim.steps=30", "sim.record_every=3", "swarm.box_max_m=[15.0, 15.0]"]
    ref = run_batch(load_scenario("ch2_sine", sets))
    by_t = {round(t, 9): q for t, q in zip(ref.t_s, ref.positions)}
    run = "ros2live"
    host, port = router.removeprefix("tcp/").rsplit(":", 1)
    setargs = [a for s in sets for a in ("--set", s)]
    stats = tmp_path / "stats.json"
    br = ChildProc(sys.executable, "-m", "bridges.cli", "ros2", "--connect", router, "--run", run, "--hz", "1000",
                   "--set", "publish.per_agent='none'", "--stats-out", str(stats))
    got: list = []
    with sdk_session(router, messages_dir):
        sub = sdk.ROS2Subscriber("/swarm/poses", "geometry_msgs/msg/PoseArray", got.append, router_ip=host,
                                 router_port=int(port))
        # the bridge's PoseArray publisher in the graph: the path SDK <- bridge exists before the world starts
        wait_for(lambda: "/swarm/poses" in dict(sdk.get_topic_names_and_types(router_ip=host, router_port=int(port),
                                                                              timeout=1.0)), 90, "the bridge's topics")
        time.sleep(1.0)  # the SDK's subscription reaching the bridge's session through the router
        agents = subprocess.Popen([sys.executable, "-m", "agent.cli", "--ids", "0-4", "--scenario", "ch2_sine", *setargs,
                                   "--connect", router, "--run", run], stderr=subprocess.DEVNULL)
        world = subprocess.run([sys.executable, "-m", "world.cli.swarm_world", "--scenario", "ch2_sine", *setargs,
                                "--connect", router, "--run", run, "--out", str(tmp_path / "w")],
                               stderr=subprocess.PIPE, text=True, timeout=600)
        assert world.returncode == 0, world.stderr
        br.pr.wait(timeout=60)  # the world's ctl stop ends the bridge, after its last snapshot
        wait_for(lambda: got and round(convert.time_s(got[-1].header.stamp), 9) == round(ref.t_s[-1], 9), 30,
                 "the run's last step as a PoseArray")
        sub.close()
    agents.wait(timeout=60)
    assert br.pr.returncode == 0, br.err.decode()
    counts = json.loads(stats.read_text())["counts"]
    assert counts["truth"] == len(ref.positions) == counts["published"] + counts.get("superseded", 0)
    assert len(got) == counts["published"] and counts["ctl_stop"] == 1
    for pa in got:
        np.testing.assert_array_equal([[p.position.x, p.position.y] for p in pa.poses],
                                      by_t[round(convert.time_s(pa.header.stamp), 9)])
    # and the standalone world's run folder exports like any run: every step, the batch engine's poses
    from world.runs.export_mcap import export_mcap
    from world.runs.trajectory import load_trajectory

    tr = load_trajectory(tmp_path / "w")
    np.testing.assert_array_equal(tr["q"], np.stack(ref.positions))
    counts = export_mcap(tmp_path / "w", tmp_path / "w.mcap")
    assert counts["/swarm/poses"] == len(ref.positions) and counts["/swarm/agent4/odom"] == len(ref.positions)

"""swarm-bridge ros2 against an independent rmw_zenoh implementation (zenoh-ros2-sdk), offline.

A batch run's recorded steps are published as the world publishes them (``Truth`` on
``world/truth``); the bridge (a real ``swarm-bridge ros2`` process) republishes them as ROS 2
topics, and the SDK, as a ROS 2 node would, discovers them through the graph tokens and decodes
them with its own type hashes and message definitions.
"""

from __future__ import annotations

import json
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
            for f in frames[1:]:
                pub.put(proto.truth_key(RUN), _truth(f))
                time.sleep(0.05)  # pacing only: the bridge may merge frames closer than 1 / hz = 1 ms
            wait_for(lambda: len(got["poses"]) >= len(frames) - 1 and len(got["odom"]) >= len(frames) - 1
                     and len(got["markers"]) >= len(frames) - 1, 90, "every frame")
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

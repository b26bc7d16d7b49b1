"""swarm-bridge ros2 driving ROS 2 robots: realtime agents (swarm-agent processes) act only on the
obs the bridge makes from each robot's ROS 2 Odometry; their commands reach the robots as
geometry_msgs/Twist; a PoseStamped on /goal_pose (as RViz2's "2D Goal Pose" sends) is the swarm's
target. The robots are simulated on the ROS side with zenoh-ros2-sdk (an independent rmw_zenoh
implementation): velocity-commanded holonomic bases publishing their odometry at 50 Hz."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ChildProc
from tests.ros2_peer import sdk_session, wait_for, write_messages_dir

pytestmark = pytest.mark.integration

RUN = "ros2r"
N = 3
DT = 0.02
GOAL = (4.0, 3.0)

AGENT_CONFIG = f"""
n_agents = {N}
dt_s = {DT}
clock = "realtime"
comm_range_m = 3.0

[control]
law = "multi_com"
d_m = 1.0
c1_alpha = 100.0
c1_beta = 50.0
c1_mt = 0.5
c1_mc = 1.0
c1_sc = 1.0
"""

BRIDGE_CONFIG = f"""
[publish]
source = "obs"
hz = 10.0
link_range_m = 3.0

[swarm]
dt_s = {DT}
dim = 2

[safety]
cmd_timeout_s = 0.5
max_speed_mps = 1.5
max_accel_mps2 = 3.0
""" + "".join(f"""
[[robots]]
id = {i}
cmd_topic = "/robot{i}/cmd_vel"
cmd_type = "twist"
pose_topic = "/robot{i}/odom"
pose_type = "odometry"
""" for i in range(N))


class SimRobots:
    """N holonomic bases on the ROS side: Twist in (world axes: the bridge's cmd_frame = world),
    v follows the command at once, Odometry out at 50 Hz, all through the SDK."""

    def __init__(self, sdk, host: str, port: int, q0: np.ndarray) -> None:
        self.q = q0.astype(float).copy()
        self.v = np.zeros_like(self.q)
        self.cmds: list[list[tuple[float, float, float]]] = [[] for _ in q0]
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.pubs = [sdk.ROS2Publisher(f"/robot{i}/odom", "nav_msgs/msg/Odometry", node_name=f"robot{i}",
                                       router_ip=host, router_port=port) for i in range(len(q0))]
        self.subs = [sdk.ROS2Subscriber(f"/robot{i}/cmd_vel", "geometry_msgs/msg/Twist", self._on_cmd(i),
                                        node_name=f"robot{i}_base", router_ip=host, router_port=port)
                     for i in range(len(q0))]
        self.types = self.pubs[0].session_mgr.store.types
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _on_cmd(self, i):
        def cb(tw):
            with self.lock:
                self.v[i] = (tw.linear.x, tw.linear.y)
                self.cmds[i].append((time.monotonic(), tw.linear.x, tw.linear.y))
        return cb

    def _odom(self, i, t):
        T = self.types
        zero = np.zeros(36)
        q, v = self.q[i], self.v[i]
        return dict(
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int((t % 1) * 1e9)),
                                            frame_id="world"),
            child_frame_id=f"robot{i}",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=float(q[0]), y=float(q[1]), z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)), covariance=zero),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)), covariance=zero))

    def _loop(self) -> None:
        last = time.monotonic()
        while not self.stop.is_set():
            time.sleep(0.02)
            now = time.monotonic()
            with self.lock:
                self.q += self.v * min(now - last, 0.1)
                msgs = [self._odom(i, time.time()) for i in range(len(self.q))]
            last = now
            for pub, m in zip(self.pubs, msgs):
                pub.publish(**m)

    def com_error(self) -> float:
        with self.lock:
            return math.dist(self.q.mean(axis=0), GOAL)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)
        for e in (*self.pubs, *self.subs):
            e.close()


def test_ros2_robots_follow_agents_to_a_goal_pose_and_brake_when_the_agents_are_killed(router, tmp_path):
    import zenoh_ros2_sdk as sdk

    host, port = router.removeprefix("tcp/").rsplit(":", 1)
    (tmp_path / "agent.toml").write_text(AGENT_CONFIG)
    (tmp_path / "ros2.toml").write_text(BRIDGE_CONFIG)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    stats = tmp_path / "stats.json"
    bridge = ChildProc(sys.executable, "-m", "bridges.cli", "ros2", "--connect", router, "--run", RUN,
                       "--config", str(tmp_path / "ros2.toml"), "--stats-out", str(stats))
    agents = subprocess.Popen([sys.executable, "-m", "agent.cli", "--ids", f"0-{N - 1}", "--config",
                               str(tmp_path / "agent.toml"), "--connect", router, "--run", RUN], env=env,
                              stderr=subprocess.DEVNULL)
    q0 = np.array([[0.0, 0.0], [1.2, 0.0], [0.0, 1.2]])
    try:
        with sdk_session(router, write_messages_dir(tmp_path / "msgs")):
            robots = SimRobots(sdk, host, int(port), q0)
            robots.thread.start()
            goal = sdk.ROS2Publisher("/goal_pose", "geometry_msgs/msg/PoseStamped", node_name="rviz2",
                                     router_ip=host, router_port=int(port))
            poses: list = []
            watch = sdk.ROS2Subscriber("/swarm/poses", "geometry_msgs/msg/PoseArray", poses.append,
                                       router_ip=host, router_port=int(port))
            T = goal.session_mgr.store.types
            e0 = robots.com_error()

            def send_goal():  # RViz sends one PoseStamped per click: a click every 2 s until the robots move
                goal.publish(header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                                             frame_id="world"),
                             pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=GOAL[0], y=GOAL[1], z=0.0),
                                                              orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))

            clicks = [0.0]

            def moved_in():
                if time.monotonic() - clicks[0] > 2.0:
                    send_goal()
                    clicks[0] = time.monotonic()
                return robots.com_error() < 0.3 * e0
            wait_for(moved_in, 180, "the robots' CoM within 30 % of its start distance from the goal", every_s=0.1)
            assert all(len(c) > 10 for c in robots.cmds)          # the agents' commands came as Twists
            assert any(abs(x) + abs(y) > 0.05 for c in robots.cmds for _, x, y in c)
            with robots.lock:
                dmin = min(math.dist(robots.q[i], robots.q[j]) for i in range(N) for j in range(i + 1, N))
            assert dmin > 0.2
            wait_for(lambda: poses, 60, "a PoseArray made from the robots' obs")
            assert len(poses[-1].poses) == N

            # kill -9 the agents: their liveliness tokens vanish, the bridge brakes every robot
            agents.send_signal(signal.SIGKILL)
            agents.wait(timeout=30)
            killed = time.monotonic()

            def braked():
                with robots.lock:
                    last = [c[-1] for c in robots.cmds]
                return all(t > killed and x == 0.0 and y == 0.0 for t, x, y in last)
            wait_for(braked, 30, "zero Twists to every robot after the agents died")
            with robots.lock:
                first_zero = [next(t for t, x, y in c if t > killed and x == 0.0 and y == 0.0) for c in robots.cmds]
            time.sleep(1.0)
            with robots.lock:
                assert np.abs(robots.v).max() == 0.0                 # still stopped a second later
            watch.close()
            goal.close()
            robots.close()
    finally:
        if agents.poll() is None:
            agents.kill()
            agents.wait()
        bridge.pr.send_signal(signal.SIGINT)
        try:
            bridge.pr.wait(timeout=60)
        except subprocess.TimeoutExpired:
            bridge.pr.kill()
            bridge.pr.wait()
    assert bridge.pr.returncode == 0, bridge.err.decode()
    # the brake came well inside the command timeout plus a busy machine's scheduling
    assert max(first_zero) - killed < 5.0, [t - killed for t in first_zero]
    s = json.loads(stats.read_text())
    for i in map(str, range(N)):
        r = s["robots"][i]
        assert r["counts"]["failsafes"] >= 1 and r["state"] == "failsafe"
        assert 0.0 <= r["failsafe_s"] < 5.0
        assert r["counts"]["obs"] > 50 and r["counts"]["setpoints"] > 50
    assert s["counts"]["goals"] >= 1 and s["counts"]["target_sent"] > 10
    assert "robot 0: failsafe" in bridge.err.decode()

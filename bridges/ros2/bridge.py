"""`swarm-bridge ros2`, the runner: one Zenoh client that is also a ROS 2 node in rmw_zenoh's format.

Swarm -> ROS 2 (``publish.source``): the world's ``world/truth`` (simulation) or every agent's
newest ``Obs`` and ``Belief`` (robots) becomes, at most ``publish.hz`` times a second (a fresh
snapshot goes out at once when the last one is at least 1/hz old, else at the next slot):
PoseArray ``poses``, per agent Odometry ``agent<i>/odom`` (or PoseStamped ``agent<i>/pose``),
MarkerArray ``markers``, ``/tf`` and a DiagnosticArray. Groups for the colours come from the
agents' ``Cmd.group``.

ROS 2 -> swarm: a PoseStamped on ``target.topic`` becomes ``TargetPose`` on ``target/<m>``
(re-published at ``target.rate_hz``, as ``swarm-bridge target`` does). Per ``[[robots]]`` entry
the robot's pose topic becomes its agent's ``Obs`` and the agent's ``Cmd`` its ROS 2 command
(bridges/ros2/drive.py: the MAVLink bridge's safety layer), with a ``BridgeStatus`` at 1 Hz.

The ROS graph: one NN token for the node and one MP / MS token per topic (bridges/ros2/wire.py),
so ``ros2 node list`` / ``ros2 topic list`` on rmw_zenoh see the bridge. Inbound ROS samples are
taken on ``<domain>/<topic>/*/*`` and checked: another type (``unknown_type``), another hash
(``wrong_hash``), Humble's ``TypeHashNotSupported`` (``humble``, with one line saying to use Jazzy
or later), a payload that does not parse (``malformed``): counted and dropped, never fatal.
Publishers seen in the graph on topics this bridge does not read under its namespace are counted
(``unknown_topic``) and named once in the log.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import time
from collections import Counter, deque
from typing import Any, Callable

import msgspec
import numpy as np
import zenoh

from agent import protocol as proto
from agent.runtime.transport import Transport
from bridges.ros2 import convert, wire
from bridges.ros2.config import CMD_TYPES, POSE_TYPES, Ros2Config
from bridges.ros2.drive import RobotCore, command_msg
from bridges.ros2.fastcdr import FastEncoder

__all__ = ["Ros2Bridge", "RosNode", "RosPublisher"]

log = logging.getLogger("swarmsense.ros2")

TARGET_FRESH_S = 1.0
"""Targets older than this are not put in a driven robot's obs (as the MAVLink bridge)."""


def percentiles(values, qs=(50, 99)) -> dict[str, float]:
    if not values:
        return {}
    a = np.asarray(values, float) * 1e3
    return {**{f"p{q}": round(float(np.percentile(a, q)), 3) for q in qs}, "max": round(float(a.max()), 3), "n": len(a)}


class RosPublisher:
    """One ROS 2 publisher: CDR payload, rmw_zenoh attachment, its graph token."""

    def __init__(self, node: RosNode, topic_fq: str, ros_type: str, qos: str, entity_id: int) -> None:
        self.topic, self.ros_type = topic_fq, ros_type
        self.key = wire.data_key(node.domain, topic_fq, ros_type)
        self.gid = os.urandom(16)
        self.seq = 0
        self.sent = 0
        self._pub = node.tr.session.declare_publisher(self.key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._enc = zenoh.Encoding("application/cdr")
        self.token = node.tr.declare_token(wire.endpoint_token(node.domain, node.zid, node.node_id, entity_id, "MP",
                                                               node.namespace, node.name, topic_fq, ros_type, qos))

    def put(self, msg: Any, wall_s: float) -> int:
        return self.put_bytes(wire.encode(msg, self.ros_type), wall_s)

    def put_bytes(self, payload: bytes, wall_s: float) -> int:
        """An already encoded CDR payload (bridges/ros2/fastcdr.py)."""
        self.seq += 1
        self._pub.put(payload, encoding=self._enc, attachment=wire.attachment(self.seq, int(wall_s * 1e9), self.gid))
        self.sent += 1
        return len(payload)

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except zenoh.ZError:
            pass


class RosNode:
    """The bridge as one ROS 2 node: its NN token, publishers (MP) and subscriptions (MS)."""

    def __init__(self, tr: Transport, domain: int, namespace: str, name: str) -> None:
        self.tr, self.domain, self.namespace, self.name = tr, domain, namespace, name
        self.zid = tr.zid
        self.node_id = 0
        self._next_entity = 10
        self.drops = wire.Drops()
        self.received: Counter = Counter()
        self.publishers: list[RosPublisher] = []
        self.reads: set[str] = set()
        self._warned: set[str] = set()
        tr.declare_token(wire.node_token(domain, self.zid, self.node_id, namespace, name))

    def _entity(self) -> int:
        self._next_entity += 1
        return self._next_entity

    def publisher(self, topic_fq: str, ros_type: str, qos: str = wire.QOS_DEFAULT) -> RosPublisher:
        pub = RosPublisher(self, topic_fq, ros_type, qos, self._entity())
        self.publishers.append(pub)
        return pub

    def subscribe(self, topic_fq: str, ros_type: str, on_msg: Callable[[Any], None]) -> None:
        """``on_msg(msg)`` on the loop for every well-formed ``ros_type`` sample on ``topic_fq``."""
        want_dds, want_hash = wire.dds_type(ros_type), wire.type_hash(ros_type)
        self.reads.add(topic_fq)

        def on_sample(key: str, payload: bytes) -> None:
            parts = wire.parse_data_key(key)
            if parts is None or parts[1] != topic_fq:
                self.drops.add(topic_fq, "bad_key")
                return
            _, _, dds, hsh = parts
            if (why := wire.humble_refusal(hsh)) is not None:
                self.drops.add(topic_fq, "humble")
                self._warn_once(f"humble:{topic_fq}", f"{topic_fq}: {why}")
                return
            if dds != want_dds:
                self.drops.add(topic_fq, "unknown_type")
                self._warn_once(f"type:{topic_fq}:{dds}", f"{topic_fq}: a {dds} sample, this bridge reads {ros_type}")
                return
            if hsh != want_hash:
                self.drops.add(topic_fq, "wrong_hash")
                self._warn_once(f"hash:{topic_fq}:{hsh}", f"{topic_fq}: type hash {hsh}, {ros_type} is {want_hash} "
                                                          "(another ROS 2 release's definition?)")
                return
            msg = wire.decode(payload, ros_type, self.drops, topic_fq)
            if msg is None:
                return
            self.received[topic_fq] += 1
            try:
                on_msg(msg)
            except (ValueError, TypeError, AttributeError, OverflowError) as exc:  # a message whose values do not fit
                self.drops.add(topic_fq, "unusable")
                self._warn_once(f"use:{topic_fq}", f"{topic_fq}: sample not usable ({exc})")

        self.tr.subscribe(f"{self.domain}/{topic_fq.lstrip('/')}/*/*", on_sample)
        # after the subscription: a peer that sees the token can publish and be heard (one session, in order)
        self.tr.declare_token(wire.endpoint_token(self.domain, self.zid, self.node_id, self._entity(), "MS",
                                                  self.namespace, self.name, topic_fq, ros_type))

    def watch_graph(self) -> None:
        """Name (once) Humble peers and publishers on topics under the namespace nobody here reads."""
        def on_token(key: str, alive: bool) -> None:
            t = wire.parse_token(key)
            if not alive or t is None or t["zid"] == self.zid or t["kind"] not in ("MP", "MS"):
                return
            if (why := wire.humble_refusal(t["hash"])) is not None:
                self.drops.add(t["topic"], "humble_peer")
                self._warn_once(f"humble:{t['topic']}", f"{t['topic']} ({t['node']}): {why}")
            elif (t["kind"] == "MP" and t["topic"].startswith(self.namespace.rstrip("/") + "/")
                  and t["topic"] not in self.reads and t["topic"] not in {p.topic for p in self.publishers}):
                self.drops.add(t["topic"], "unknown_topic")
                self._warn_once(f"topic:{t['topic']}", f"{t['topic']} ({t['node']}): a publisher on a topic this "
                                                       f"bridge does not read (it reads {', '.join(sorted(self.reads)) or 'none'})")

        self.tr.watch_alive(f"{wire.ADMIN}/{self.domain}/**", on_token)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning("%s", text)

    def close(self) -> None:
        for p in self.publishers:
            p.close()


class Ros2Bridge:
    def __init__(self, cfg: Ros2Config, run: str, tr: Transport, *, hz: float | None = None,
                 wall: Callable[[], float] = time.time, clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg, self.run_id, self.tr, self.wall, self.clock = cfg, run, tr, wall, clock
        self.hz = hz if hz is not None else cfg.publish.hz
        self.dim = cfg.swarm.dim
        self.counts: Counter = Counter()
        self.sdrops = proto.DropCounter()
        self.latency: deque = deque(maxlen=4096)
        """Seconds from a snapshot's arrival to its last ROS 2 message sent."""
        self.node: RosNode | None = None
        self._snap: convert.Snapshot | None = None
        self._snap_at = 0.0
        self._last_pub = -math.inf
        self._wake = asyncio.Event()
        self._stop = asyncio.Event()
        self._groups: dict[int, int] = {}
        self._beliefs: dict[int, np.ndarray] = {}
        self._obs: dict[int, proto.Obs] = {}
        self._targets: dict[int, tuple[float, proto.TargetPose]] = {}
        self._goal: proto.TargetPose | None = None
        self._goal_t0: float | None = None
        self.robots: dict[int, RobotCore] = {}
        self._robot_cfg = {rb.id: rb for rb in cfg.robots}
        self._robot_wake: dict[int, asyncio.Event] = {}
        self._cmd_pub: dict[int, RosPublisher] = {}
        self.pubs: dict[str, RosPublisher] = {}
        self._odom: dict[int, RosPublisher] = {}
        self._fast = FastEncoder(cfg.ros.frame_id)

    # ------------------------------------------------------------------ set-up
    def start(self) -> None:
        c, r = self.cfg, self.cfg.ros
        import scipy.spatial  # noqa: F401  (links and minimum distance: imported now, not in the first snapshot)

        wire.store()  # rosbags' type store (~0.5 s the first time)
        self.node = node = RosNode(self.tr, r.domain, r.namespace, r.node)
        p = c.publish
        if p.source != "none":
            if p.poses:
                self.pubs["poses"] = node.publisher(c.topic(p.poses), "geometry_msgs/msg/PoseArray")
            if p.markers:
                self.pubs["markers"] = node.publisher(c.topic(p.markers), "visualization_msgs/msg/MarkerArray")
            if p.tf:
                self.pubs["tf"] = node.publisher("/tf", "tf2_msgs/msg/TFMessage", wire.QOS_TF)
            if p.diagnostics:
                self.pubs["diagnostics"] = node.publisher(c.topic(p.diagnostics), "diagnostic_msgs/msg/DiagnosticArray")
            if p.source == "truth":
                self.tr.subscribe(proto.truth_key(self.run_id), self._on_truth)
            else:
                self.tr.subscribe(proto.obs_sub(self.run_id), self._on_obs)
            self.tr.subscribe(proto.belief_sub(self.run_id), self._on_belief)
            if p.groups:
                self.tr.subscribe(proto.cmd_sub(self.run_id), self._on_group)
        if c.target.topic:
            node.subscribe(c.topic(c.target.topic), "geometry_msgs/msg/PoseStamped", self._on_goal)
        if self.robots or c.robots:
            self.tr.subscribe(proto.target_sub(self.run_id), self._on_target)
        for rb in c.robots:
            core = RobotCore(rb.id, rb.cmd_type, rb.pose_type, self.dim, c.swarm.dt_s, c.limits, c.safety,
                             rb.cmd_frame, rb.velocity_tau_s)
            self.robots[rb.id] = core
            self._robot_wake[rb.id] = asyncio.Event()
            self._cmd_pub[rb.id] = node.publisher(c.topic(rb.cmd_topic), CMD_TYPES[rb.cmd_type])
            node.subscribe(c.topic(rb.pose_topic), POSE_TYPES[rb.pose_type],
                           lambda msg, i=rb.id: self._on_pose(i, msg))
            self.tr.subscribe(proto.cmd_key(self.run_id, rb.id), lambda k, b, i=rb.id: self._on_cmd(i, b))
            self.tr.watch_alive(proto.alive_key(self.run_id, rb.id), lambda k, a, i=rb.id: self._on_alive(i, a))
        self.tr.subscribe(proto.ctl_key(self.run_id), self._on_ctl)
        node.watch_graph()

    # ------------------------------------------------------------------ swarm in
    def _on_truth(self, key: str, payload: bytes) -> None:
        msg = proto.decode("truth", payload, self.sdrops)
        if msg is None or not msg.pos_m:
            return
        self.counts["truth"] += 1
        self._offer(convert.Snapshot.of_truth(msg))

    def _on_obs(self, key: str, payload: bytes) -> None:
        msg = proto.decode("obs", payload, self.sdrops)
        if msg is None or msg.handshake or len(msg.pos_m) not in (2, 3):
            return
        self.counts["obs"] += 1
        self._obs[msg.id] = msg
        ids = sorted(self._obs)
        newest = max(self._obs[i].t_s for i in ids)
        ids = [i for i in ids if newest - self._obs[i].t_s <= 1.0 and len(self._obs[i].pos_m) == len(msg.pos_m)]
        q = np.array([self._obs[i].pos_m for i in ids], float)
        v = np.array([self._obs[i].vel_mps for i in ids], float)
        targets: list = []
        for o in (self._obs[i] for i in ids):
            for t in o.targets:
                while len(targets) <= t.target:
                    targets.append(None)
                targets[t.target] = (np.asarray(t.pos_m, float), np.asarray(t.vel_mps, float))
        self._offer(convert.Snapshot(newest, max(self._obs[i].tick for i in ids), ids, q, v, targets))

    def _offer(self, snap: convert.Snapshot) -> None:
        if self._snap is not None:
            self.counts["superseded"] += 1  # a newer snapshot came before this one's slot: only the newest goes out
        self._snap, self._snap_at = snap, self.clock()
        self._wake.set()

    def _on_belief(self, key: str, payload: bytes) -> None:
        msg = proto.decode("belief", payload, self.sdrops)
        if msg is not None and len(msg.com_m) in (2, 3):
            self._beliefs[msg.id] = np.asarray(msg.com_m, float)

    def _on_group(self, key: str, payload: bytes) -> None:
        msg = proto.decode("cmd", payload, self.sdrops)
        if msg is not None and msg.group >= 0:
            self._groups[msg.id] = msg.group

    def _on_ctl(self, key: str, payload: bytes) -> None:
        msg = proto.decode("ctl", payload, self.sdrops)
        if msg is not None and msg.kind == "stop":
            self.counts["ctl_stop"] += 1
            self._stop.set()

    # ------------------------------------------------------------------ ROS 2 out
    def publish(self, s: convert.Snapshot) -> None:
        """Every configured message of one snapshot."""
        c, fid = self.cfg, self.cfg.ros.frame_id
        now = self.wall()
        s.groups, s.beliefs = self._groups, {i: b for i, b in self._beliefs.items()}
        fast = self._fast
        if "poses" in self.pubs:
            self.pubs["poses"].put_bytes(fast.pose_array(s), now)
        if c.publish.per_agent == "odometry":
            for i, payload in fast.odometries(s):
                self._agent_pub(i, "odom", "nav_msgs/msg/Odometry").put_bytes(payload, now)
        elif c.publish.per_agent == "pose":
            PS = wire.store().types["geometry_msgs/msg/PoseStamped"]
            pa = convert.pose_array(s, fid)
            for i, pose in zip(s.ids, pa.poses):
                self._agent_pub(i, "pose", "geometry_msgs/msg/PoseStamped").put(PS(header=pa.header, pose=pose), now)
        if "markers" in self.pubs:
            obstacles = [(o.center_m, o.radius_m) for o in c.obstacles]
            self.pubs["markers"].put(convert.markers(s, fid, agent_size_m=c.publish.agent_size_m,
                                                     range_m=c.publish.link_range_m, obstacles=obstacles), now)
        if "tf" in self.pubs:
            self.pubs["tf"].put_bytes(fast.tf_message(s), now)
        if "diagnostics" in self.pubs:
            extra = [(f"robot{i}", {k: float(v) for k, v in r.counts.items()}) for i, r in sorted(self.robots.items())]
            vals = {**convert.swarm_metrics(s), "snapshots": float(self.counts["published"] + 1),
                    "inbound_dropped": float(sum(self.node.drops.values()))}
            self.pubs["diagnostics"].put(convert.diagnostics(s.t_s, vals, extra=extra), now)
        self.counts["published"] += 1
        self.counts["poses"] += len(s.ids)

    def _agent_pub(self, i: int, leaf: str, ros_type: str) -> RosPublisher:
        pub = self._odom.get(i)
        if pub is None:
            pub = self._odom[i] = self.node.publisher(self.cfg.topic(f"{convert.agent_frame(i)}/{leaf}"), ros_type)
        return pub

    async def _publish_loop(self) -> None:
        """Leading-edge rate limit: a snapshot goes out at once if the last went >= 1/hz ago,
        else at the next slot (only the newest one waiting)."""
        period = 1.0 / self.hz
        while not self._stop.is_set():
            if self._snap is None:
                self._wake.clear()
                await self._wake.wait()
                continue
            wait = period - (self.clock() - self._last_pub)
            if wait > 0:
                await asyncio.sleep(wait)
                continue
            snap, self._snap = self._snap, None
            self._last_pub = self.clock()
            self.publish(snap)
            self.latency.append(self.clock() - self._snap_at)

    # ------------------------------------------------------------------ target in
    def _on_goal(self, msg) -> None:
        now = self.wall()
        if self._goal_t0 is None:
            self._goal_t0 = now
        tp = convert.target_from_pose(msg, self.cfg.target.index, self.dim, int(math.floor(now / self.cfg.swarm.dt_s)),
                                      now - self._goal_t0)
        if tp is None:
            self.node.drops.add(self.cfg.topic(self.cfg.target.topic), "nonfinite")
            return
        self.counts["goals"] += 1
        self._goal = tp
        self._put_goal()

    def _put_goal(self) -> None:
        g, now = self._goal, self.wall()
        tp = proto.TargetPose(int(math.floor(now / self.cfg.swarm.dt_s)), g.target, now - self._goal_t0, g.pos_m, g.vel_mps)
        self.tr.put(proto.target_key(self.run_id, g.target), proto.encode(tp))
        self.counts["target_sent"] += 1

    async def _goal_loop(self) -> None:
        while not self._stop.is_set():
            await asyncio.sleep(1.0 / self.cfg.target.rate_hz)
            if self._goal is not None:
                self._put_goal()

    # ------------------------------------------------------------------ robots
    def _on_target(self, key: str, payload: bytes) -> None:
        msg = proto.decode("target", payload, self.sdrops, dim=self.dim)
        if msg is not None:
            self._targets[msg.target] = (self.wall(), msg)

    def _targets_seen(self, pos: np.ndarray, now: float) -> list[proto.TargetSeen]:
        out = []
        for m, (at, tp) in sorted(self._targets.items()):
            if now - at <= TARGET_FRESH_S and len(tp.pos_m) == self.dim and \
                    math.dist(tp.pos_m, pos[:self.dim]) <= self.cfg.target.range_m:
                out.append(proto.TargetSeen(m, tp.pos_m, tp.vel_mps))
        return out

    def _obstacles_seen(self, pos: np.ndarray) -> list[proto.ObstacleSeen]:
        rng = self.cfg.swarm.obstacle_range_m
        return [proto.ObstacleSeen(o.center_m, o.radius_m) for o in self.cfg.obstacles
                if math.dist(o.center_m, pos[:self.dim]) - o.radius_m <= rng]

    def _on_pose(self, i: int, msg) -> None:
        core, now = self.robots[i], self.wall()
        if not core.on_pose(msg, POSE_TYPES[self._robot_cfg[i].pose_type], now):
            return
        obs = core.obs(now, self._targets_seen(core.pos, now), self._obstacles_seen(core.pos))
        if obs is not None:
            self.tr.put(proto.obs_key(self.run_id, i), proto.encode(obs))

    def _on_cmd(self, i: int, payload: bytes) -> None:
        if self.robots[i].on_cmd(payload, self.clock(), int(math.floor(self.wall() / self.cfg.swarm.dt_s))):
            self._robot_wake[i].set()

    def _on_alive(self, i: int, alive: bool) -> None:
        self.robots[i].on_alive(alive, self.clock())
        if not alive:
            log.warning("ros2 bridge: agent %d is gone: braking its robot", i)
            self._robot_wake[i].set()

    async def _robot_loop(self, i: int) -> None:
        core, rb, wake = self.robots[i], self._robot_cfg[i], self._robot_wake[i]
        period = 1.0 / rb.setpoint_hz
        pub = self._cmd_pub[i]
        while not self._stop.is_set():
            wake.clear()
            try:
                async with asyncio.timeout(period):
                    await wake.wait()
            except TimeoutError:
                pass
            sp = core.setpoint(self.clock())
            if sp is None:
                continue
            kind, vec = sp
            quat = core.quat if rb.cmd_frame == "body" else None
            pub.put(command_msg(rb.cmd_type, kind, vec, t_s=self.wall(), frame_id=self.cfg.ros.frame_id,
                                body_quat=quat), self.wall())

    async def _status_loop(self) -> None:
        while not self._stop.is_set():
            for i, core in self.robots.items():
                self.tr.put(proto.bridge_status_key(self.run_id, i), msgspec.msgpack.encode(core.status()))
            try:
                async with asyncio.timeout(1.0):
                    await self._stop.wait()
            except TimeoutError:
                pass

    # ------------------------------------------------------------------ run
    async def run(self, duration_s: float | None = None, stop: asyncio.Event | None = None) -> None:
        """Until ``ctl`` stop, ``stop`` set, or ``duration_s``."""
        if self.node is None:
            self.start()

        async def until_done() -> None:
            waits = [asyncio.ensure_future(self._stop.wait())]
            if stop is not None:
                waits.append(asyncio.ensure_future(stop.wait()))
            try:
                await asyncio.wait(waits, timeout=duration_s, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for w in waits:
                    w.cancel()
            self.stop()

        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._publish_loop())
            tg.create_task(self._goal_loop())
            tg.create_task(self._status_loop())
            for i in self.robots:
                tg.create_task(self._robot_loop(i))
            tg.create_task(until_done())
        if self._snap is not None:  # the newest snapshot (a run's last Truth comes just before its ctl stop)
            snap, self._snap = self._snap, None
            self.publish(snap)
            self.latency.append(self.clock() - self._snap_at)
        self._final_brake()

    def stop(self) -> None:
        """End ``run`` (from the loop's thread): the loops finish, every robot gets a stop command."""
        self._stop.set()
        self._wake.set()
        for w in self._robot_wake.values():
            w.set()

    def _final_brake(self) -> None:
        """At exit every driven robot gets a stop command."""
        for i, core in self.robots.items():
            if core.pos is None:
                continue
            rb = self._robot_cfg[i]
            vec = -2.0 * core.vel if rb.cmd_type == "accel_stamped" else np.zeros(3)
            self._cmd_pub[i].put(command_msg(rb.cmd_type, "stop", vec, t_s=self.wall(), frame_id=self.cfg.ros.frame_id,
                                             body_quat=None), self.wall())

    def summary(self) -> dict[str, Any]:
        node = self.node
        return {"counts": dict(self.counts), "latency_ms": percentiles(list(self.latency)),
                "ros_received": dict(node.received) if node else {}, "ros_dropped": dict(node.drops) if node else {},
                "swarm_dropped": {f"{c}:{r}": n for c, rs in self.sdrops.by_reason.items() for r, n in rs.items()},
                "sent": {p.topic: p.sent for p in (node.publishers if node else [])},
                "robots": {i: {"state": r.state, "counts": dict(r.counts), "refused": dict(r.refused),
                               "limited": dict(r.limited), "failsafe_s": r.failsafe_s} for i, r in self.robots.items()}}


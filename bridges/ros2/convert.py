"""Swarm data <-> ROS 2 messages, pure (rosbags' Jazzy message classes; no session, no clock).

Frames (docs/ros2.md): every pose is in ``frame_id`` (default ``world``: the swarm's world
frame, x and y horizontal, z up; in 2-D z = 0). Agent i is also the tf frame ``agent<i>`` (its
child frame in Odometry and /tf), orientation identity: an agent has no heading, so its twist in
the child frame is its world-frame velocity. Stamps are the simulation time ``t_s`` (world truth)
or the wall time of the observation (robots), as builtin_interfaces/Time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from agent import protocol as proto
from bridges.ros2.wire import store

__all__ = ["GROUP_RGBA", "Snapshot", "agent_frame", "diagnostics", "markers", "odometries", "pose_array",
           "pose_of", "stamp", "target_from_pose", "tf_message", "time_s"]

GROUP_RGBA = ((0.12, 0.47, 0.71, 1.0), (1.0, 0.50, 0.05, 1.0), (0.17, 0.63, 0.17, 1.0), (0.58, 0.40, 0.74, 1.0),
              (0.55, 0.34, 0.29, 1.0), (0.89, 0.47, 0.76, 1.0), (0.50, 0.50, 0.50, 1.0), (0.74, 0.74, 0.13, 1.0))
"""Agent colour per group (tracked target index), cycled."""
TARGET_RGBA = (0.84, 0.15, 0.16, 1.0)
PREDATOR_RGBA = (0.0, 0.0, 0.0, 1.0)
COM_RGBA = (1.0, 0.84, 0.0, 1.0)
LINK_RGBA = (0.6, 0.6, 0.6, 0.6)
OBSTACLE_RGBA = (0.4, 0.4, 0.4, 0.8)
BELIEF_RGBA = (0.0, 0.75, 0.75, 0.9)


@dataclass
class Snapshot:
    """The swarm at one instant, whatever the source (world truth, or robots' obs and beliefs)."""

    t_s: float
    """Stamp [s]: simulation time (truth) or wall time (obs)."""
    tick: int
    ids: list[int]
    q: np.ndarray
    """(n, dim) positions [m; world frame], row i belongs to ``ids[i]``."""
    p: np.ndarray
    """(n, dim) velocities [m/s; world frame]."""
    targets: list[tuple[np.ndarray, np.ndarray] | None] = field(default_factory=list)
    predators: list[tuple[np.ndarray, np.ndarray] | None] = field(default_factory=list)
    groups: dict[int, int] = field(default_factory=dict)
    """Agent id -> tracked target (``Cmd.group``), when known."""
    beliefs: dict[int, np.ndarray] = field(default_factory=dict)
    """Agent id -> its local CoM estimate (``Belief.com_m``) [m]."""

    @classmethod
    def of_truth(cls, msg: proto.Truth) -> Snapshot:
        q = np.asarray(msg.pos_m, float)
        dim = q.shape[1] if q.ndim == 2 else 0

        def split(rows):
            return [(np.asarray(t[:dim], float), np.asarray(t[dim:2 * dim], float)) if len(t) >= 2 * dim else None
                    for t in rows]

        return cls(msg.t_s, msg.tick, list(msg.ids), q, np.asarray(msg.vel_mps, float), split(msg.targets),
                   split(msg.predators))


def stamp(t_s: float):
    T = store().types["builtin_interfaces/msg/Time"]
    sec = math.floor(t_s)
    ns = min(int(round((t_s - sec) * 1e9)), 999_999_999)
    return T(sec=int(sec), nanosec=ns)


def time_s(t) -> float:
    return float(t.sec) + float(t.nanosec) * 1e-9


def _types():
    return store().types


def _header(t_s: float, frame_id: str):
    return _types()["std_msgs/msg/Header"](stamp=stamp(t_s), frame_id=frame_id)


def _point(v: Sequence[float]):
    x = [float(c) for c in v] + [0.0] * (3 - len(v))
    return _types()["geometry_msgs/msg/Point"](x=x[0], y=x[1], z=x[2])


def _vec(v: Sequence[float]):
    x = [float(c) for c in v] + [0.0] * (3 - len(v))
    return _types()["geometry_msgs/msg/Vector3"](x=x[0], y=x[1], z=x[2])


def _identity():
    return _types()["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)


def _pose(v: Sequence[float]):
    return _types()["geometry_msgs/msg/Pose"](position=_point(v), orientation=_identity())


def agent_frame(i: int) -> str:
    return f"agent{int(i)}"


def pose_array(s: Snapshot, frame_id: str):
    """geometry_msgs/msg/PoseArray: one pose per agent, in ``s.ids`` order."""
    return _types()["geometry_msgs/msg/PoseArray"](header=_header(s.t_s, frame_id), poses=[_pose(r) for r in s.q])


def odometries(s: Snapshot, frame_id: str) -> list[tuple[int, Any]]:
    """(id, nav_msgs/msg/Odometry) per agent: pose in ``frame_id``, twist in ``agent<i>`` (its axes
    are the world's), covariances zero (truth) ."""
    T = _types()
    zero = np.zeros(36, dtype=np.float64)
    out = []
    for i, q, p in zip(s.ids, s.q, s.p):
        pose = T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(q), covariance=zero)
        tw = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=_vec(p), angular=_vec(())), covariance=zero)
        out.append((int(i), T["nav_msgs/msg/Odometry"](header=_header(s.t_s, frame_id), child_frame_id=agent_frame(i),
                                                       pose=pose, twist=tw)))
    return out


def tf_message(s: Snapshot, frame_id: str):
    """tf2_msgs/msg/TFMessage: ``frame_id`` -> ``agent<i>`` for every agent."""
    T = _types()
    tfs = [T["geometry_msgs/msg/TransformStamped"](
        header=_header(s.t_s, frame_id), child_frame_id=agent_frame(i),
        transform=T["geometry_msgs/msg/Transform"](translation=_vec(q), rotation=_identity()))
        for i, q in zip(s.ids, s.q)]
    return T["tf2_msgs/msg/TFMessage"](transforms=tfs)


def _color(rgba):
    return _types()["std_msgs/msg/ColorRGBA"](r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _marker(s: Snapshot, frame_id: str, ns: str, mid: int, kind: str, *, action: str = "ADD", pose=None,
            scale=(1.0, 1.0, 1.0), rgba=(1.0, 1.0, 1.0, 1.0), points=(), colors=()):
    T = _types()
    M = T["visualization_msgs/msg/Marker"]
    return M(header=_header(s.t_s, frame_id), ns=ns, id=int(mid), type=getattr(M, kind), action=getattr(M, action),
             pose=pose if pose is not None else _pose(()), scale=_vec(scale), color=_color(rgba),
             lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
             points=list(points), colors=list(colors), texture_resource="",
             texture=T["sensor_msgs/msg/CompressedImage"](header=_header(0.0, ""), format="",
                                                          data=np.zeros(0, dtype=np.uint8)),
             uv_coordinates=[], text="", mesh_resource="",
             mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
             mesh_use_embedded_materials=False)


def links(q: np.ndarray, range_m: float) -> np.ndarray:
    """(m, 2) index pairs i < j closer than ``range_m`` (sorted)."""
    if len(q) < 2 or not range_m > 0:
        return np.zeros((0, 2), dtype=np.intp)
    from scipy.spatial import cKDTree

    return np.asarray(sorted(map(tuple, cKDTree(q).query_pairs(range_m, output_type="ndarray"))),
                      dtype=np.intp).reshape(-1, 2)


def markers(s: Snapshot, frame_id: str, *, agent_size_m: float, range_m: float,
            obstacles: Sequence[tuple[Sequence[float], float]] = ()):
    """visualization_msgs/msg/MarkerArray: ``agents`` (sphere list, coloured by group), ``links``
    (line list, pairs within ``range_m``), ``com`` (the swarm's centre of mass), ``targets/<k>``,
    ``predators/<k>`` (DELETE while absent), ``obstacles/<k>`` (cylinders), ``beliefs`` (each agent's
    local CoM estimate, when beliefs are heard)."""
    T = _types()
    out = []
    d = agent_size_m
    cols = [_color(GROUP_RGBA[s.groups.get(i, 0) % len(GROUP_RGBA)]) for i in s.ids]
    out.append(_marker(s, frame_id, "agents", 0, "SPHERE_LIST", scale=(d, d, d), rgba=GROUP_RGBA[0],
                       points=[_point(r) for r in s.q], colors=cols))
    pairs = links(s.q, range_m)
    pts = [_point(s.q[k]) for pair in pairs for k in pair]
    out.append(_marker(s, frame_id, "links", 0, "LINE_LIST", scale=(0.05 * d, 0.0, 0.0), rgba=LINK_RGBA, points=pts))
    if len(s.q):
        out.append(_marker(s, frame_id, "com", 0, "SPHERE", pose=_pose(s.q.mean(axis=0)), scale=(d, d, d), rgba=COM_RGBA))
    for ns, rows, rgba in (("targets", s.targets, TARGET_RGBA), ("predators", s.predators, PREDATOR_RGBA)):
        for k, tr in enumerate(rows):
            if tr is None:
                out.append(_marker(s, frame_id, ns, k, "SPHERE", action="DELETE"))
            else:
                out.append(_marker(s, frame_id, ns, k, "SPHERE", pose=_pose(tr[0]), scale=(2 * d, 2 * d, 2 * d), rgba=rgba))
    for k, (c, r) in enumerate(obstacles):
        out.append(_marker(s, frame_id, "obstacles", k, "CYLINDER", pose=_pose(c), scale=(2 * r, 2 * r, 1.0),
                           rgba=OBSTACLE_RGBA))
    if s.beliefs:
        ids = sorted(s.beliefs)
        out.append(_marker(s, frame_id, "beliefs", 0, "SPHERE_LIST", scale=(0.5 * d,) * 3, rgba=BELIEF_RGBA,
                           points=[_point(s.beliefs[i]) for i in ids]))
    return T["visualization_msgs/msg/MarkerArray"](markers=out)


def swarm_metrics(s: Snapshot) -> dict[str, float]:
    """What a bridge can say about the swarm from one snapshot (the world's full metrics are in
    metrics.json): agents, CoM, CoM to target 0, minimum inter-agent distance, mean speed."""
    n = len(s.q)
    out: dict[str, float] = {"agents": float(n), "tick": float(s.tick), "t_s": float(s.t_s)}
    if n:
        com = s.q.mean(axis=0)
        for k, c in zip("xyz", com):
            out[f"com_{k}_m"] = float(c)
        out["mean_speed_mps"] = float(np.linalg.norm(s.p, axis=1).mean()) if len(s.p) else math.nan
        if s.targets and s.targets[0] is not None:
            out["com_error_m"] = float(np.linalg.norm(com - s.targets[0][0][: len(com)]))
        if n > 1:
            from scipy.spatial import cKDTree

            dist, _ = cKDTree(s.q).query(s.q, k=2)
            out["min_distance_m"] = float(dist[:, 1].min())
    return out


def diagnostics(t_s: float, values: dict[str, float], name: str = "swarmsense", level: int = 0, message: str = "",
                extra: Sequence[tuple[str, dict[str, float]]] = ()):
    """diagnostic_msgs/msg/DiagnosticArray: one status ``name`` holding ``values`` (as text, 9
    significant digits), then one per ``extra`` (name, values)."""
    T = _types()

    def status(nm, vals, lvl=0, msg=""):
        kv = [T["diagnostic_msgs/msg/KeyValue"](key=str(k), value=f"{v:.9g}") for k, v in vals.items()]
        return T["diagnostic_msgs/msg/DiagnosticStatus"](level=bytes([lvl])[0], name=nm, message=msg,
                                                          hardware_id="swarmsense", values=kv)

    return T["diagnostic_msgs/msg/DiagnosticArray"](header=_header(t_s, ""),
                                                    status=[status(name, values, level, message),
                                                            *(status(n, v) for n, v in extra)])


def pose_of(msg: Any, ros_type: str) -> tuple[np.ndarray, np.ndarray | None, np.ndarray] | None:
    """(position [m], velocity [m/s] in the pose's frame or None, orientation x,y,z,w) of a
    PoseStamped, Pose or Odometry (whose twist is in its child frame: rotated into the parent's)."""
    if ros_type == "geometry_msgs/msg/PoseStamped":
        pose, vel = msg.pose, None
    elif ros_type == "geometry_msgs/msg/Pose":
        pose, vel = msg, None
    elif ros_type == "nav_msgs/msg/Odometry":
        pose = msg.pose.pose
        lin = msg.twist.twist.linear
        vel = np.array([lin.x, lin.y, lin.z], float)
    else:
        return None
    o = pose.orientation
    quat = np.array([o.x, o.y, o.z, o.w], float)
    pos = np.array([pose.position.x, pose.position.y, pose.position.z], float)
    if vel is not None:
        vel = rotate(quat, vel)
    return pos, vel, quat


def rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by the unit quaternion (x, y, z, w) (identity if the norm is off by > 1e-3)."""
    x, y, z, w = quat
    nrm = math.sqrt(x * x + y * y + z * z + w * w)
    if not abs(nrm - 1.0) < 1e-3:
        return v
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def target_from_pose(msg: Any, target: int, dim: int, tick: int, t_s: float,
                     vel_mps: Sequence[float] | None = None) -> proto.TargetPose | None:
    """A PoseStamped (RViz's 2D Goal Pose, a tracker) as the swarm's virtual target ``target``,
    the message ``swarm-bridge target`` publishes; None if a coordinate is not finite."""
    p = msg.pose.position
    pos = [float(p.x), float(p.y), float(p.z)][:dim]
    vel = list(vel_mps)[:dim] if vel_mps is not None else [0.0] * dim
    if not all(math.isfinite(c) and abs(c) < 1e10 for c in pos + vel):
        return None
    return proto.TargetPose(int(tick), int(target), float(t_s), pos, [float(v) for v in vel])

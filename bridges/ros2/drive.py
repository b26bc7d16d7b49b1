"""One ROS 2 robot as agent ``id``, pure: its pose in, the agent's ``Cmd`` through the MAVLink
bridge's safety layer (bridges/safety.py), a ROS 2 command out. Times are passed in.

* Pose -> ``Obs``: an Odometry gives position and velocity (its twist, in the child frame,
  rotated into the parent frame); a PoseStamped gives the position and a finite-difference
  velocity, low-passed (time constant ``velocity_tau_s``). At most one obs per wall-clock tick.
* ``Cmd`` -> refused by ``check_cmd`` (nonfinite, wrong_dim, wrong_id, stale, future_tick,
  out_of_order, undecodable: counted) or kept; ``limit_accel`` clips it (accel, speed, geofence).
* ``setpoint(now)``: the command to send. Twist / TwistStamped: the velocity v_sp += a dt (dt
  at most 0.2 s), kept within 1 m/s of the measured velocity (anti wind-up) and under the speed
  limit; AccelStamped: a. No fresh command for ``cmd_timeout_s``, or the agent's liveliness
  token gone -> failsafe: velocity 0 (Twist) or a braking acceleration -v * 2/s (AccelStamped),
  until commands come back.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from agent import protocol as proto
from bridges.config import SafetyPart
from bridges.ros2.convert import pose_of, rotate, stamp
from bridges.ros2.wire import store
from bridges.safety import Limits, check_cmd, limit_accel

__all__ = ["RobotCore", "command_msg", "yaw_of"]

BRAKE_GAIN_PER_S = 2.0
"""AccelStamped failsafe: a = -gain * v [1/s]."""


def yaw_of(quat: np.ndarray) -> float:
    x, y, z, w = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class RobotCore:
    def __init__(self, agent_id: int, cmd_type: str, pose_type: str, dim: int, dt_s: float, limits: Limits,
                 safety: SafetyPart, cmd_frame: str = "world", velocity_tau_s: float = 0.05) -> None:
        self.id, self.cmd_type, self.pose_type, self.dim, self.dt_s = agent_id, cmd_type, pose_type, dim, dt_s
        self.limits, self.safety, self.cmd_frame, self.tau = limits, safety, cmd_frame, velocity_tau_s
        self.pos: np.ndarray | None = None
        """Position [m; world frame, 3 values] from the newest pose."""
        self.vel = np.zeros(3)
        """Velocity [m/s; world frame]."""
        self.quat = np.array([0.0, 0.0, 0.0, 1.0])
        self._pose_wall: float | None = None
        self._last_obs_tick = -(1 << 62)
        self.cmd: proto.Cmd | None = None
        self.cmd_at = -math.inf
        self._cmd_tick = -(1 << 62)
        self.alive = False
        self.gone_at = -math.inf
        self.v_sp: np.ndarray | None = None
        self._sp_at: float | None = None
        self.state = "waiting"
        """waiting (no command yet), driving, failsafe."""
        self.failsafe_s = -1.0
        self.refused: Counter = Counter()
        self.limited: Counter = Counter()
        self.counts: Counter = Counter()

    # ------------------------------------------------------------------ in
    def on_pose(self, msg, ros_type: str, wall_s: float) -> bool:
        """Take a pose; False (counted) if it is unusable (non-finite, absurd)."""
        got = pose_of(msg, ros_type)
        if got is None:
            self.counts["pose_unknown_type"] += 1
            return False
        pos, vel, quat = got
        if not (np.all(np.isfinite(pos)) and np.all(np.abs(pos) < 1e10)
                and (vel is None or (np.all(np.isfinite(vel)) and np.all(np.abs(vel) < 1e10)))):
            self.counts["pose_nonfinite"] += 1
            return False
        if vel is None:  # finite difference, low-passed
            if self.pos is None or self._pose_wall is None or not wall_s > self._pose_wall:
                vel = self.vel if self.pos is not None else np.zeros(3)
            else:
                dt = wall_s - self._pose_wall
                raw = (pos - self.pos) / dt
                k = dt / (self.tau + dt) if dt < 0.5 else 1.0
                vel = self.vel + k * (raw - self.vel)
        self.pos, self.vel, self.quat, self._pose_wall = pos, vel, quat, wall_s
        self.counts["poses"] += 1
        return True

    def obs(self, wall_s: float, targets: list[proto.TargetSeen], obstacles: list[proto.ObstacleSeen]) -> proto.Obs | None:
        """The obs of this wall-clock tick from the newest pose (None: none yet, or already sent)."""
        if self.pos is None:
            return None
        tick = int(math.floor(wall_s / self.dt_s))
        if tick <= self._last_obs_tick:
            return None
        self._last_obs_tick = tick
        d = self.dim
        self.counts["obs"] += 1
        return proto.Obs(tick, self.id, wall_s, self.pos[:d].tolist(), self.vel[:d].tolist(), [], targets, obstacles)

    def on_cmd(self, payload: bytes, now: float, now_tick: int) -> bool:
        drops = proto.DropCounter()
        msg = proto.decode("cmd", payload, drops)
        if msg is None:
            self._refuse(next(iter(drops.by_reason.get("cmd", {"undecodable": 1}))))
            return False
        why = check_cmd(msg.accel_mps2, msg.id, msg.tick, own_id=self.id, dim=self.dim, now_tick=now_tick,
                        last_tick=self._cmd_tick, limits=self.limits)
        if why is not None:
            self._refuse(why)
            return False
        if msg.tick < 0:  # a handshake ack
            return False
        self.counts["cmd"] += 1
        self.cmd, self._cmd_tick, self.cmd_at = msg, msg.tick, now
        return True

    def _refuse(self, reason: str) -> None:
        self.refused[reason] += 1

    def on_alive(self, alive: bool, now: float) -> None:
        if self.alive and not alive:
            self.gone_at = now
        self.alive = alive

    # ------------------------------------------------------------------ out
    def fresh(self, now: float) -> bool:
        return self.cmd is not None and self.alive and now - self.cmd_at <= self.safety.cmd_timeout_s

    def setpoint(self, now: float) -> tuple[str, np.ndarray] | None:
        """("velocity" | "accel", world-frame 3-vector) to send now; None before the first pose.
        Updates ``state`` and the failsafe counters."""
        if self.pos is None:
            return None
        d = self.dim
        if self.fresh(now):
            self.state = "driving"
            a, acted = limit_accel(np.asarray(self.cmd.accel_mps2, float), self.pos[:d], self.vel[:d], self.limits)
            for rule in acted:
                self.limited[rule] += 1
            a3 = np.zeros(3)
            a3[:d] = a
            self.counts["setpoints"] += 1
            if self.cmd_type == "accel_stamped":
                self._sp_at = now
                return "accel", a3
            if self.v_sp is None:
                self.v_sp = self.vel.copy()
            dt = 0.0 if self._sp_at is None else min(max(now - self._sp_at, 0.0), 0.2)
            self._sp_at = now
            v = self.v_sp + a3 * dt
            v[:d] = np.clip(v[:d], self.vel[:d] - 1.0, self.vel[:d] + 1.0)
            if d == 2:
                v[2] = 0.0
            speed = float(np.linalg.norm(v))
            if speed > self.limits.max_speed_mps:
                v *= self.limits.max_speed_mps / speed
            self.v_sp = v
            return "velocity", v.copy()
        if self.state == "driving":
            since = self.cmd_at if self.alive else max(self.cmd_at, self.gone_at)
            self.failsafe_s = round(now - min(since, now), 3)
            self.counts["failsafes"] += 1
            self.state = "failsafe"
        self.v_sp, self._sp_at = None, None
        self.counts["brakes"] += 1
        if self.cmd_type == "accel_stamped":
            return "accel", -BRAKE_GAIN_PER_S * self.vel
        return "velocity", np.zeros(3)

    def status(self) -> proto.BridgeStatus:
        return proto.BridgeStatus(self.id, self.state, 0, dict(self.refused), dict(self.limited), dict(self.counts),
                                  {}, self.failsafe_s)


def command_msg(cmd_type: str, kind: str, vec: np.ndarray, *, t_s: float, frame_id: str, body_quat: np.ndarray | None):
    """The ROS 2 message for ``(kind, vec)``: Twist / TwistStamped (velocity) or AccelStamped;
    with ``body_quat`` the vector is rotated into the robot's frame (its inverse rotation)."""
    T = store().types
    v = np.asarray(vec, float)
    if body_quat is not None:
        x, y, z, w = body_quat
        v = rotate(np.array([-x, -y, -z, w]), v)
    lin = T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))
    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    hdr = T["std_msgs/msg/Header"](stamp=stamp(t_s), frame_id=frame_id)
    if cmd_type == "accel_stamped":
        return T["geometry_msgs/msg/AccelStamped"](header=hdr, accel=T["geometry_msgs/msg/Accel"](linear=lin, angular=zero))
    tw = T["geometry_msgs/msg/Twist"](linear=lin, angular=zero)
    if cmd_type == "twist_stamped":
        return T["geometry_msgs/msg/TwistStamped"](header=hdr, twist=tw)
    return tw

"""``ros2.toml``: what ``swarm-bridge ros2`` publishes, reads and drives, strict like every config
here (unknown keys, wrong types, out-of-range values and bad ROS names are one-line errors naming
the key).

```toml
[ros]
domain = 0              # ROS_DOMAIN_ID
namespace = "/swarm"    # relative topics below live here
node = "swarmsense"     # the node `ros2 node list` shows
distro = "jazzy"        # jazzy | kilted | rolling (humble is refused: no type hashes)
frame_id = "world"      # the swarm's world frame; agent i is tf frame agent<i>

[publish]
source = "truth"        # truth: world/truth (simulation) | obs: the agents' obs + beliefs (robots)
hz = 10.0               # at most this many updates per second (--hz)
poses = "poses"         # geometry_msgs/PoseArray ("" = off)
per_agent = "odometry"  # odometry (agent<i>/odom) | pose (agent<i>/pose) | none
markers = "markers"     # visualization_msgs/MarkerArray ("" = off)
tf = true               # /tf: frame_id -> agent<i>
diagnostics = "/diagnostics"

[target]                # a PoseStamped becomes the swarm's virtual target (as swarm-bridge target)
topic = "/goal_pose"    # RViz2's "2D Goal Pose" tool publishes here ("" = off)

[[robots]]              # drive a ROS 2 robot as agent `id`
id = 0
cmd_topic = "/robot0/cmd_vel"
cmd_type = "twist"      # twist | twist_stamped (velocity integrated from u) | accel_stamped
pose_topic = "/robot0/odom"
pose_type = "odometry"  # odometry | pose_stamped (velocity by finite difference)
```
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import msgspec

from agent.config import ConfigError
from bridges.config import Obstacle, SafetyPart, check_fence, check_obstacles, load_config, parse_config
from bridges.ros2 import wire
from bridges.safety import Limits

__all__ = ["CMD_TYPES", "POSE_TYPES", "Ros2Config", "load_ros2_config", "parse_ros2_config"]

Pos = Annotated[float, msgspec.Meta(gt=0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]

CMD_TYPES = {"twist": "geometry_msgs/msg/Twist", "twist_stamped": "geometry_msgs/msg/TwistStamped",
             "accel_stamped": "geometry_msgs/msg/AccelStamped"}
POSE_TYPES = {"odometry": "nav_msgs/msg/Odometry", "pose_stamped": "geometry_msgs/msg/PoseStamped"}


class _S(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    pass


class RosPart(_S):
    domain: Annotated[int, msgspec.Meta(ge=0, le=232)] = 0
    """ROS_DOMAIN_ID: the first chunk of every data key and graph token."""
    namespace: str = "/swarm"
    node: str = "swarmsense"
    distro: str = "jazzy"
    """jazzy, kilted or rolling; humble is refused (rmw_zenoh Humble has no type hashes)."""
    frame_id: str = "world"
    """The swarm's world frame id [m; x, y horizontal, z up]."""


class PublishPart(_S):
    source: Literal["truth", "obs", "none"] = "truth"
    """truth: the world's ``world/truth`` (simulation); obs: every agent's newest ``Obs`` and
    ``Belief`` (robots, where no world runs); none: publish nothing (a driving-only bridge)."""
    hz: Pos = 10.0
    """Updates per second at most (a fresh snapshot goes out at once if the last was >= 1/hz ago)."""
    poses: str = "poses"
    per_agent: Literal["odometry", "pose", "none"] = "odometry"
    markers: str = "markers"
    tf: bool = True
    diagnostics: str = "/diagnostics"
    agent_size_m: Pos = 0.5
    """Diameter of an agent's sphere in the markers [m]."""
    link_range_m: NonNeg = 0.0
    """Links drawn between agents closer than this [m] (the radio range; 0: no links)."""
    groups: bool = True
    """Colour agents by the group in their ``Cmd`` (subscribes to agent/*/cmd)."""


class TargetPart(_S):
    topic: str = "/goal_pose"
    """geometry_msgs/PoseStamped in; "" = no target input."""
    index: Annotated[int, msgspec.Meta(ge=0)] = 0
    """The target index m it becomes (``target/<m>``)."""
    rate_hz: Pos = 20.0
    """The newest goal is re-published this often (bridges take targets at most 1 s old)."""
    range_m: float = math.inf
    """Robots driven here get the target in their obs within this distance [m]."""


class SwarmPart(_S):
    dt_s: Pos = 0.02
    """The agents' tick [s]: obs and targets are numbered ``wall_tick(dt_s)``."""
    dim: Literal[2, 3] = 2
    obstacle_range_m: NonNeg = 10.0


class RobotPart(_S):
    id: Annotated[int, msgspec.Meta(ge=0)]
    cmd_topic: str
    pose_topic: str
    cmd_type: Literal["twist", "twist_stamped", "accel_stamped"] = "twist"
    cmd_frame: Literal["world", "body"] = "world"
    """world: the command's axes are the world frame's (holonomic robots, Crazyswarm2's world
    cmd_vel); body: rotated into the robot's heading from its pose (a base_link cmd_vel)."""
    pose_type: Literal["odometry", "pose_stamped"] = "odometry"
    velocity_tau_s: Pos = 0.05
    """pose_stamped: low-pass time constant of the finite-difference velocity [s]."""
    setpoint_hz: Pos = 20.0
    """Commands go out at least this often (a fresh agent command at once)."""


class Ros2Config(_S):
    ros: RosPart = msgspec.field(default_factory=RosPart)
    publish: PublishPart = msgspec.field(default_factory=PublishPart)
    target: TargetPart = msgspec.field(default_factory=TargetPart)
    swarm: SwarmPart = msgspec.field(default_factory=SwarmPart)
    safety: SafetyPart = msgspec.field(default_factory=SafetyPart)
    robots: list[RobotPart] = msgspec.field(default_factory=list)
    obstacles: list[Obstacle] = msgspec.field(default_factory=list)
    """Known obstacles: drawn in the markers, and put in the driven robots' obs."""

    def __post_init__(self) -> None:
        r = self.ros
        if r.distro.lower() == "humble":
            raise ConfigError("ros.distro: ROS 2 Humble's rmw_zenoh has no type hashes (TypeHashNotSupported) "
                              "and cannot talk to this bridge: use Jazzy or later")
        if r.distro.lower() not in ("jazzy", "kilted", "rolling"):
            raise ConfigError(f"ros.distro: {r.distro!r}: jazzy, kilted or rolling")
        if not wire.is_token(r.node):
            raise ConfigError(f"ros.node: {r.node!r} is not a ROS 2 node name (letters, digits, _)")
        if not wire.is_token(r.frame_id):
            raise ConfigError(f"ros.frame_id: {r.frame_id!r}: letters, digits and _")
        try:
            wire.full_name(r.namespace, "x")
        except ValueError as exc:
            raise ConfigError(f"ros.namespace: {exc}") from None
        p = self.publish
        names = [(f"publish.{k}", getattr(p, k)) for k in ("poses", "markers", "diagnostics") if getattr(p, k)]
        if self.target.topic:
            names.append(("target.topic", self.target.topic))
        for i, rb in enumerate(self.robots):
            names += [(f"robots[{i}].cmd_topic", rb.cmd_topic), (f"robots[{i}].pose_topic", rb.pose_topic)]
        for key, name in names:
            try:
                wire.full_name(r.namespace, name)
            except ValueError as exc:
                raise ConfigError(f"{key}: {exc}") from None
        ids = [rb.id for rb in self.robots]
        if len(set(ids)) != len(ids):
            raise ConfigError("robots: two entries drive the same agent id")
        check_obstacles(self.obstacles, self.swarm.dim)
        s, dim = self.safety, self.swarm.dim
        check_fence(s.fence_min_m, s.fence_max_m, dim)

    def topic(self, name: str) -> str:
        """The fully qualified topic of a configured name (relative ones under ros.namespace)."""
        return wire.full_name(self.ros.namespace, name)

    @property
    def limits(self) -> Limits:
        s = self.safety
        return Limits(max_speed_mps=s.max_speed_mps, max_accel_mps2=s.max_accel_mps2,
                      fence_min_m=tuple(s.fence_min_m), fence_max_m=tuple(s.fence_max_m),
                      max_cmd_age_ticks=s.max_cmd_age_ticks)


def parse_ros2_config(text: str, overrides: list[str] = (), source: str = "ros2 config") -> Ros2Config:
    return parse_config(text, overrides, source, Ros2Config)


def load_ros2_config(path: str | Path | None, overrides: list[str] = ()) -> Ros2Config:
    """``ros2.toml`` (None: every default) after ``--set`` overrides; ConfigError on bad input."""
    return load_config(path, overrides, Ros2Config, "ros2")

"""The mocap bridge's configuration: strict TOML (``--config bridge.toml``) plus flags.

Like an agent config (agent/config.py): unknown keys, wrong types and out-of-range values are
one-line errors naming the key. Every key has a default except what only the lab knows: the
system (``type``, ``host``) and which rigid body is which agent (``[map]``), which the command
line may give instead (``--type``, ``--host``, ``--map body=id``). Example::

    type = "vicon"
    host = "192.0.2.10"            # the mocap server (a lab network; tests use 127.0.0.1)
    dt_s = 0.02                    # = the agents' dt_s: obs ticks are wall_tick(dt_s)
    dim = 2                        # ground robots: the swarm frame's x, y

    [map]                          # rigid body name -> agent id
    rovio1 = 0
    rovio2 = 1

    [frame]                        # mocap frame -> swarm frame (docs/robots.md)
    up = "z"                       # "y" for a Y-up Motive stream
    origin_m = [0.0, 0.0, 0.0]     # the swarm origin, in mocap coordinates [m]
    yaw_deg = 0.0                  # swarm x axis, counter-clockwise from mocap x seen from above

    [[targets]]                    # a tracked rigid body published as target 0
    body = "wand"
    index = 0
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import msgspec

from agent.config import ConfigError, convert_strict, toml_with_overrides

__all__ = ["MocapConfig", "FrameConfig", "VelocityConfig", "LimitsConfig", "TargetBody", "StaticObstacle",
           "MOCAP_TYPES", "load_mocap_config", "parse_map", "ConfigError"]

MOCAP_TYPES = ("mock", "vicon", "optitrack", "qualisys", "vrpn")
"""The libmotioncapture backends the bridge accepts (``motioncapture.connect`` types)."""

Pos = Annotated[float, msgspec.Meta(gt=0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]
AgentId = Annotated[int, msgspec.Meta(ge=0)]


class FrameConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How mocap coordinates become swarm coordinates: p = Rz(-yaw) U (p_mocap - origin)."""

    up: Literal["z", "y"] = "z"
    """The mocap system's vertical axis: VICON, Qualisys and VRPN stream Z-up; Motive streams
    Y-up unless set to Z-up. "y" turns (x, y, z) into (x, -z, y) (a rotation about x)."""
    origin_m: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """The swarm frame's origin [m; mocap frame, as streamed]."""
    yaw_deg: float = 0.0
    """The swarm x axis, counter-clockwise from the (Z-up) mocap x axis seen from above [deg]."""


class VelocityConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Velocity from a filtered finite difference of successive accepted positions."""

    tau_s: NonNeg = 0.05
    """Time constant of the first-order low-pass on the difference quotient [s] (0: raw)."""
    reset_gap_s: Pos = 0.25
    """A body unseen this long restarts its filter: the next difference seeds it [s]."""


class LimitsConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """What a sample must satisfy to be used; refusals are counted per body and reason."""

    max_speed_mps: Pos = 10.0
    """A jump faster than this from the last accepted position is refused (a mislabel) [m/s]."""
    relock_after: Annotated[int, msgspec.Meta(ge=1)] = 5
    """After this many refused jumps in a row the body is taken where it now is (re-identified)."""
    max_age_s: Pos = 0.1
    """A body whose newest accepted sample is older than this gets no obs (it is lost) [s]."""
    quat_norm_tol: Annotated[float, msgspec.Meta(gt=0, le=1)] = 0.1
    """A rotation whose quaternion norm is off 1 by more than this is refused (corrupt data)."""


class TargetBody(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A rigid body published as a target (``Obs.targets``) instead of as an agent."""

    body: str
    index: Annotated[int, msgspec.Meta(ge=0)] = 0
    """The target index the agents know it by (< their n_targets)."""
    range_m: Pos = math.inf
    """Agents within this distance of it see it (inf: every agent, the dissertation's default)."""


class StaticObstacle(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A surveyed obstacle (a disc or ball) sent to agents within ``obstacle_range_m``."""

    center_m: list[float]
    """Centre [m; swarm frame]."""
    radius_m: Pos


class MocapConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Everything ``swarm-bridge mocap`` needs besides the Zenoh endpoint and run name."""

    type: Literal["mock", "vicon", "optitrack", "qualisys", "vrpn"] | None = None
    """The mocap system (libmotioncapture backend). Required (here or ``--type``)."""
    host: str = "127.0.0.1"
    """The mocap server's address (``hostname`` of the backend; unused by mock)."""
    options: dict[str, str] = {}
    """More backend settings passed to ``motioncapture.connect`` as they are, e.g.
    ``port_command = "1510"`` (optitrack), ``port = "22222"`` (qualisys), ``rigid_bodies`` (mock)."""
    map: dict[str, AgentId] = {}
    """Rigid body name -> agent id: the bodies published as agents. Required (or ``--map``)."""
    n_agents: Annotated[int, msgspec.Meta(ge=1)] | None = None
    """Agent ids must be below this (None: no check)."""
    dt_s: Pos = 0.02
    """The agents' tick [s]: an obs of a frame received at wall time t has tick floor(t / dt_s);
    at most one obs per body per tick (the newest frame), for all bodies at once."""
    dim: Literal[2, 3] = 2
    publish_pose: bool = False
    """Also publish each mapped body's 3-D pose (``BodyPose`` on ``agent/<id>/pose``), for vehicle
    bridges that forward it to the vehicle (``swarm-bridge crazyflie``'s extpos)."""
    connect_timeout_s: Pos = 5.0
    """The server must answer, and stream a mapped body, within this [s]; else an error."""
    stall_timeout_s: Pos = 2.0
    """No frame at all for this long while running is an error: the bridge stops [s]."""
    stats_every_s: NonNeg = 10.0
    """Log the frame-rate and dropout statistics this often [s] (0: only at the end)."""
    obstacle_range_m: Pos = math.inf
    """Agents get the obstacles whose boundary is within this distance [m]."""
    frame: FrameConfig = msgspec.field(default_factory=FrameConfig)
    velocity: VelocityConfig = msgspec.field(default_factory=VelocityConfig)
    limits: LimitsConfig = msgspec.field(default_factory=LimitsConfig)
    targets: list[TargetBody] = []
    obstacles: list[StaticObstacle] = []

    def __post_init__(self) -> None:
        if len(self.frame.origin_m) != 3:
            raise ConfigError("frame.origin_m: needs 3 coordinates (mocap frame)")
        if not all(math.isfinite(x) for x in (*self.frame.origin_m, self.frame.yaw_deg)):
            raise ConfigError("frame: origin_m and yaw_deg must be finite")
        for i, ob in enumerate(self.obstacles):
            if len(ob.center_m) != self.dim:
                raise ConfigError(f"obstacles[{i}].center_m: needs {self.dim} coordinates (dim = {self.dim})")
        seen: dict[int, str] = {}
        for body, agent in self.map.items():
            if agent in seen:
                raise ConfigError(f"map: bodies {seen[agent]!r} and {body!r} are both agent {agent}")
            seen[agent] = body
            if self.n_agents is not None and agent >= self.n_agents:
                raise ConfigError(f"map.{body}: agent id {agent} outside 0..{self.n_agents - 1}")
        for i, t in enumerate(self.targets):
            if t.body in self.map:
                raise ConfigError(f"targets[{i}].body: {t.body!r} is mapped to an agent too")

    def check_complete(self) -> None:
        """What must be known before connecting (after the flags are merged in)."""
        if self.type is None:
            raise ConfigError(f"type: which mocap system? one of {', '.join(MOCAP_TYPES)} (--type or type = ...)")
        if not self.map:
            raise ConfigError("map: no rigid body mapped to an agent (--map body=id or a [map] table)")

    def connect_options(self) -> dict[str, str]:
        """The ``cfg`` dict for ``motioncapture.connect``."""
        return {"hostname": self.host, **self.options}


def parse_map(items: list[str]) -> dict[str, int]:
    """``["cf1=0", "cf2=3"]`` -> ``{"cf1": 0, "cf2": 3}``; ConfigError naming the bad item."""
    out: dict[str, int] = {}
    for item in items:
        body, sep, raw = item.partition("=")
        body = body.strip()
        try:
            agent = int(raw)
        except ValueError:
            agent = -1
        if not sep or not body or agent < 0:
            raise ConfigError(f"--map {item!r}: expected BODY=ID with ID a non-negative integer")
        if body in out:
            raise ConfigError(f"--map {item!r}: body {body!r} mapped twice")
        out[body] = agent
    return out


def load_mocap_config(path: str | Path | None, overrides: list[str] = (), flags: dict | None = None) -> MocapConfig:
    """A MocapConfig from a TOML file (None: the defaults), after ``--set`` style overrides and
    then the command line's ``flags`` (``type``, ``host``: replace; ``map``: merged in,
    ``targets``: appended)."""
    if path is None:
        text, source = "", "mocap config"
    else:
        try:
            text, source = Path(path).read_text(), str(path)
        except OSError as exc:
            raise ConfigError(f"--config {str(path)!r}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"--config {str(path)!r}: not a text (TOML) file") from None
    data = toml_with_overrides(text, list(overrides), source)
    for key, value in (flags or {}).items():
        if key == "map":
            if not isinstance(data.get("map", {}), dict):
                raise ConfigError("map: must be a table of body = agent id")
            data["map"] = {**data.get("map", {}), **value}
        elif key == "targets":
            if not isinstance(data.get("targets", []), list):
                raise ConfigError("targets: must be an array of tables ([[targets]])")
            data["targets"] = [*data.get("targets", []), *value]
        else:
            data[key] = value
    return convert_strict(data, MocapConfig)

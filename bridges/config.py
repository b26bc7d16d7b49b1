"""``bridge.toml``: what one MAVLink bridge needs, strict like an agent config (unknown keys,
wrong types and out-of-range values are one-line errors naming the key).

```toml
[swarm]                 # must match the agent config (swarm agent-config)
dt_s = 0.02             # tick length [s]: obs ticks are agent.core.clock.wall_tick(dt_s)
dim = 2                 # 2: the vehicle flies at vehicle.takeoff_alt_m, world z is not used

[vehicle]
autopilot = "px4"       # px4 (OFFBOARD) | ardupilot (copter GUIDED)
system_id = 1           # the MAVLink system id expected (0: the first one heard)
setpoint = "accel"      # accel | velocity (u integrated, for autopilots without accel setpoints)
setpoint_hz = 20.0
takeoff_alt_m = 2.5

[frame]                 # bridges/frames.py
origin_ned_m = [0.0, 0.0, 0.0]
x_heading_deg = 90.0    # world x = east, y = north, z = up

[safety]
cmd_timeout_s = 0.5     # no fresh command for this long -> brake, then hold
max_speed_mps = 5.0
max_accel_mps2 = 3.0
fence_min_m = [-50.0, -50.0]   # world frame; [] = no fence
fence_max_m = [50.0, 50.0]
```
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, TypeVar

import msgspec

from agent.config import ConfigError, convert_strict, override_keys, toml_with_overrides

from bridges.frames import Frame
from bridges.safety import Limits

T = TypeVar("T")

__all__ = ["BridgeConfig", "SwarmPart", "VehiclePart", "FramePart", "SafetyPart", "load_bridge_config",
           "parse_bridge_config"]

Pos = Annotated[float, msgspec.Meta(gt=0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]


class _S(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    pass


class SwarmPart(_S):
    dt_s: Pos = 0.02
    """Tick length [s]; the agents' ``dt_s``. Obs ticks are ``wall_tick(dt_s)``."""
    dim: Literal[2, 3] = 2
    """The agents' ``dim``. 2: horizontal only, the vehicle holds ``vehicle.takeoff_alt_m``."""
    target_range_m: float = math.inf
    """Targets (``target/<m>`` poses) within this distance go into the obs [m]."""
    obstacle_range_m: NonNeg = 10.0
    """Obstacles whose boundary is within this distance go into the obs [m]."""


class Obstacle(_S):
    center_m: list[float]
    """Centre [m; world frame, swarm.dim values]."""
    radius_m: Pos


class VehiclePart(_S):
    autopilot: Literal["px4", "ardupilot"] = "px4"
    """px4: OFFBOARD (setpoints streaming before the switch); ardupilot: copter GUIDED."""
    system_id: Annotated[int, msgspec.Meta(ge=0, le=255)] = 1
    """MAVLink system id of the vehicle (0: accept the first autopilot heard)."""
    component_id: Annotated[int, msgspec.Meta(ge=0, le=255)] = 1
    gcs_system_id: Annotated[int, msgspec.Meta(ge=1, le=255)] = 255
    """The bridge's own MAVLink system id (a ground station's)."""
    connect_timeout_s: Pos = 10.0
    """No heartbeat from the vehicle within this long at start -> a clear error."""
    heartbeat_timeout_s: Pos = 3.0
    """No heartbeat for this long in flight -> the vehicle (and its agent) is reported gone."""
    command_timeout_s: Pos = 3.0
    """How long to wait for a COMMAND_ACK (arm, takeoff, mode) [s]."""
    setpoint: Literal["accel", "velocity"] = "accel"
    """accel: type mask 3135 (acceleration only); velocity: 3527, v integrated from u."""
    setpoint_hz: Pos = 20.0
    """Setpoints are streamed at least this often (a fresh command goes out at once)."""
    telemetry_hz: NonNeg = 50.0
    """LOCAL_POSITION_NED rate asked of the vehicle (MAV_CMD_SET_MESSAGE_INTERVAL; 0: leave it)."""
    takeoff_alt_m: Pos = 2.5
    """Take-off height above home [m]; in dim 2 the flight height."""
    takeoff_timeout_s: Pos = 30.0
    arm: bool = True
    """Arm and take off at start (false: the vehicle is already flying; the bridge only switches mode)."""
    on_stop: Literal["land", "hold"] = "land"
    """What the vehicle does when the run stops or the bridge is interrupted."""
    alt_gain_per_s: Pos = 2.0
    """dim 2: vertical acceleration = gain^2 (z_sp - z) - 2 gain v_z (critically damped hold)."""


class FramePart(_S):
    origin_ned_m: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """World origin in the vehicle's local NED frame [m]."""
    x_heading_deg: float = 90.0
    """Compass heading of world +x [deg] (90: x east, y north, z up)."""


class SafetyPart(_S):
    cmd_timeout_s: Pos = 0.5
    """No fresh command for this long -> brake (velocity 0), then hold the position."""
    max_cmd_age_ticks: Annotated[int, msgspec.Meta(ge=0)] = 5
    """Commands older than this many ticks (wall clock) are dropped as stale."""
    max_speed_mps: Pos = 5.0
    max_accel_mps2: Pos = 3.0
    fence_min_m: list[float] = msgspec.field(default_factory=list)
    """Geofence box corner [m; world frame, swarm.dim values]; [] = no fence."""
    fence_max_m: list[float] = msgspec.field(default_factory=list)
    alt_min_m: NonNeg = 0.5
    """dim 3: the lowest height above the world origin the bridge lets the vehicle go [m]."""
    alt_max_m: Pos = 30.0
    """dim 3: the highest [m]."""
    hold_speed_mps: Pos = 0.3
    """After a brake, below this speed the bridge switches to a position hold."""


class BridgeConfig(_S):
    swarm: SwarmPart = msgspec.field(default_factory=SwarmPart)
    vehicle: VehiclePart = msgspec.field(default_factory=VehiclePart)
    frame: FramePart = msgspec.field(default_factory=FramePart)
    safety: SafetyPart = msgspec.field(default_factory=SafetyPart)
    obstacles: list[Obstacle] = msgspec.field(default_factory=list)
    """Known obstacles (``[[obstacles]]``), put in the obs like the world's."""

    def __post_init__(self) -> None:
        check_obstacles(self.obstacles, self.swarm.dim)
        if len(self.frame.origin_ned_m) != 3:
            raise ConfigError("frame.origin_ned_m: needs 3 values (north, east, down)")
        s, dim = self.safety, self.swarm.dim
        check_fence(s.fence_min_m, s.fence_max_m, dim)
        if s.alt_min_m >= s.alt_max_m:
            raise ConfigError("safety.alt_max_m: must be larger than alt_min_m")
        if self.vehicle.setpoint_hz < 2.0 and self.vehicle.autopilot == "px4":
            raise ConfigError("vehicle.setpoint_hz: PX4 leaves OFFBOARD below 2 Hz; use >= 2")

    @property
    def frame_map(self) -> Frame:
        return Frame(tuple(self.frame.origin_ned_m), self.frame.x_heading_deg)

    @property
    def limits(self) -> Limits:
        s = self.safety
        return Limits(max_speed_mps=s.max_speed_mps, max_accel_mps2=s.max_accel_mps2,
                      fence_min_m=tuple(s.fence_min_m), fence_max_m=tuple(s.fence_max_m),
                      max_cmd_age_ticks=s.max_cmd_age_ticks)


def check_obstacles(obstacles: list[Obstacle], dim: int) -> None:
    """Every ``[[obstacles]]`` centre has ``swarm.dim`` values (each bridge's config checks this)."""
    for i, o in enumerate(obstacles):
        if len(o.center_m) != dim:
            raise ConfigError(f"obstacles[{i}].center_m: needs swarm.dim = {dim} values")


def check_fence(fence_min_m: list[float], fence_max_m: list[float], dim: int) -> None:
    """``safety.fence_min_m`` / ``fence_max_m``: both or neither, ``dim`` values each, min < max."""
    if bool(fence_min_m) != bool(fence_max_m):
        raise ConfigError("safety.fence_min_m: give both fence corners or neither")
    if fence_min_m:
        if len(fence_min_m) != dim or len(fence_max_m) != dim:
            raise ConfigError(f"safety.fence_min_m: needs swarm.dim = {dim} values per corner")
        if any(lo >= hi for lo, hi in zip(fence_min_m, fence_max_m)):
            raise ConfigError("safety.fence_max_m: must be larger than fence_min_m on every axis")


def parse_config(text: str, overrides: list[str], source: str, kind: type[T]) -> T:
    """TOML text after ``--set`` overrides, decoded strictly into ``kind``; ConfigError on bad input.
    The one loader of every bridge's config (bridge, crazyflie, ros2)."""
    return convert_strict(toml_with_overrides(text, list(overrides), source), kind, override_keys(overrides))


def load_config(path: str | Path | None, overrides: list[str], kind: type[T], name: str) -> T:
    """The ``--config`` file (None: every default) after ``--set`` overrides; ConfigError on bad input."""
    if path is None:
        return parse_config("", overrides, f"{name} config", kind)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"--config {str(path)!r}: {exc.strerror or exc}") from None
    return parse_config(text, overrides, str(path), kind)


def parse_bridge_config(text: str, overrides: list[str] = (), source: str = "bridge config") -> BridgeConfig:
    return parse_config(text, overrides, source, BridgeConfig)


def load_bridge_config(path: str | Path | None, overrides: list[str] = ()) -> BridgeConfig:
    """``bridge.toml`` (None: every default), after ``--set`` overrides; ConfigError on bad input."""
    return load_config(path, overrides, BridgeConfig, "bridge")

"""``crazyflie.toml``: what one `swarm-bridge crazyflie` needs, strict like the MAVLink bridge's
(unknown keys, wrong types, out-of-range values: one-line errors naming the key).

```toml
[swarm]                     # must match the agent config (swarm agent-config)
dt_s = 0.02
dim = 2                     # 2: the Crazyflie flies at vehicle.takeoff_alt_m

[vehicle]
uri = "radio://0/80/2M/E7E7E7E7E7"   # or usb://0, udp://127.0.0.1:19850 (simulated)
position = "mocap"          # mocap: poses from swarm-bridge mocap (publish_pose = true), sent as extpos
                            # estimate: the Crazyflie's own stateEstimate.* (Lighthouse, Loco deck)
setpoint = "full_state"     # full_state (pos, vel, acc feed-forward) | velocity (v integrated from u)
controller = 2              # stabilizer.controller: 1 PID, 2 Mellinger, 3 INDI, 4 Brescianini
estimator = 2               # stabilizer.estimator: 1 complementary, 2 Kalman
takeoff_alt_m = 0.5

[frame]                     # the Crazyflie's frame in the swarm (world) frame, both z up
origin_m = [0.0, 0.0, 0.0]
yaw_deg = 0.0

[safety]
cmd_timeout_s = 0.3         # no fresh command -> hover; hover_land_s later -> land
battery_land_v = 3.4        # pm.vbat below this (flying) -> land
min_separation_m = 0.3
```
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import msgspec

from agent.config import ConfigError

from bridges.config import Obstacle, SwarmPart, check_fence, check_obstacles, load_config, parse_config
from bridges.crazyflie.core import CfFrame, FailsafeRules
from bridges.safety import Limits

__all__ = ["CrazyflieConfig", "CfVehiclePart", "CfFramePart", "CfSafetyPart", "load_crazyflie_config",
           "parse_crazyflie_config", "URI_PREFIXES"]

Pos = Annotated[float, msgspec.Meta(gt=0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]
URI_PREFIXES = ("radio://", "usb://", "udp://", "tcp://", "serial://", "debug://")


class _S(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    pass


class CfVehiclePart(_S):
    uri: str = ""
    """cflib link URI: ``radio://0/80/2M/E7E7E7E7E7``, ``usb://0``, ``udp://HOST:PORT`` (simulated).
    Required here or as ``--uri``."""
    position: Literal["mocap", "estimate"] = "mocap"
    """mocap: the pose from ``swarm-bridge mocap`` (``agent/<id>/pose``) is the position, forwarded as
    extpos at the mocap rate; estimate: the Crazyflie's own ``stateEstimate.*`` (logged), the bridge
    publishes the obs itself."""
    setpoint: Literal["full_state", "velocity"] = "full_state"
    """full_state: a reference integrated from u with u as acceleration feed-forward (the
    Mellinger/Brescianini controllers use it); velocity: velocity-world setpoints, v integrated from u."""
    setpoint_hz: Pos = 50.0
    """Setpoints are streamed at least this often (a fresh command goes out at once)."""
    state_log_ms: Annotated[int, msgspec.Meta(ge=10, le=2550)] = 10
    """Period of the ``stateEstimate.*`` log block [ms, multiple of 10] (the state in ``estimate`` mode,
    diagnostics in ``mocap`` mode, where a slower rate saves radio bandwidth)."""
    controller: Annotated[int, msgspec.Meta(ge=0, le=4)] = 2
    """``stabilizer.controller`` set at connect (0: leave it; 1 PID, 2 Mellinger, 3 INDI, 4 Brescianini)."""
    estimator: Annotated[int, msgspec.Meta(ge=0, le=3)] = 2
    """``stabilizer.estimator`` set at connect (0: leave it; 1 complementary, 2 Kalman, 3 UKF)."""
    extpos_std_m: Pos = 0.01
    """``locSrv.extPosStdDev``: how much the Kalman filter trusts extpos [m]."""
    arm: bool = True
    """Send the supervisor's arming request before take-off (protocol >= 12; the brushless needs it)."""
    takeoff_alt_m: Pos = 0.5
    """Take-off height [m; Crazyflie frame]; in dim 2 the flight height."""
    takeoff_s: Pos = 2.0
    """Duration of the high-level take-off (and of the landing) [s]."""
    takeoff_timeout_s: Pos = 10.0
    """Not at 90 % of the take-off height this long after the take-off command -> an error (and a landing)."""
    connect_timeout_s: Pos = 15.0
    """Link, TOCs and parameters within this long, or an error."""
    cache_dir: str = "~/.cache/swarmsense/cflib-toc"
    """TOC cache (cflib's rw_cache): the second connection skips the TOC download."""
    alt_gain_per_s: Pos = 2.0
    """dim 2 / velocity: vertical speed = gain (z_sp - z)."""


class CfFramePart(_S):
    origin_m: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """The Crazyflie frame's origin in the swarm frame [m]."""
    yaw_deg: float = 0.0
    """Angle of the Crazyflie frame's +x from the swarm's +x, counter-clockwise seen from above [deg]."""


class CfSafetyPart(_S):
    cmd_timeout_s: Pos = 0.3
    """No fresh command for this long (or the agent's liveliness token gone) -> hover."""
    hover_land_s: Pos = 2.0
    """Hovering for this long without fresh commands -> land."""
    max_cmd_age_ticks: Annotated[int, msgspec.Meta(ge=0)] = 5
    max_speed_mps: Pos = 1.0
    max_accel_mps2: Pos = 2.0
    fence_min_m: list[float] = msgspec.field(default_factory=list)
    """Geofence box corner [m; swarm frame, swarm.dim values]; [] = no fence."""
    fence_max_m: list[float] = msgspec.field(default_factory=list)
    alt_min_m: NonNeg = 0.2
    alt_max_m: Pos = 2.5
    battery_land_v: Pos = 3.4
    """pm.vbat below this while flying -> land (latched; a Crazyflie 2.x under load sags ~0.3 V)."""
    position_timeout_s: Pos = 0.3
    """No pose for this long (mocap lost, or no log packet) -> hover on the Crazyflie's estimate,
    then land after ``hover_land_s``."""
    link_timeout_s: Pos = 1.0
    """No packet from the Crazyflie for this long -> the link is reported lost."""
    min_separation_m: NonNeg = 0.3
    """Pairs closer than this (from the other agents' obs) are logged, one line per violation, and
    counted (0: not checked)."""


class CrazyflieConfig(_S):
    swarm: SwarmPart = msgspec.field(default_factory=SwarmPart)
    vehicle: CfVehiclePart = msgspec.field(default_factory=CfVehiclePart)
    frame: CfFramePart = msgspec.field(default_factory=CfFramePart)
    safety: CfSafetyPart = msgspec.field(default_factory=CfSafetyPart)
    obstacles: list[Obstacle] = msgspec.field(default_factory=list)

    def __post_init__(self) -> None:
        v, s, dim = self.vehicle, self.safety, self.swarm.dim
        if v.uri and not v.uri.startswith(URI_PREFIXES):
            raise ConfigError(f"vehicle.uri: {v.uri!r} is not a cflib URI ({', '.join(URI_PREFIXES)}...)")
        if len(self.frame.origin_m) != 3 or not all(math.isfinite(x) for x in self.frame.origin_m):
            raise ConfigError("frame.origin_m: needs 3 finite values")
        check_obstacles(self.obstacles, self.swarm.dim)
        check_fence(s.fence_min_m, s.fence_max_m, dim)
        if s.alt_min_m >= s.alt_max_m:
            raise ConfigError("safety.alt_max_m: must be larger than alt_min_m")
        if not s.alt_min_m <= v.takeoff_alt_m <= s.alt_max_m:
            raise ConfigError("vehicle.takeoff_alt_m: must lie between safety.alt_min_m and alt_max_m")

    @property
    def cf_frame(self) -> CfFrame:
        return CfFrame(tuple(self.frame.origin_m), self.frame.yaw_deg)

    @property
    def limits(self) -> Limits:
        s = self.safety
        return Limits(max_speed_mps=s.max_speed_mps, max_accel_mps2=s.max_accel_mps2,
                      fence_min_m=tuple(s.fence_min_m), fence_max_m=tuple(s.fence_max_m),
                      max_cmd_age_ticks=s.max_cmd_age_ticks)

    @property
    def rules(self) -> FailsafeRules:
        s = self.safety
        return FailsafeRules(cmd_timeout_s=s.cmd_timeout_s, hover_land_s=s.hover_land_s,
                             battery_land_v=s.battery_land_v, position_timeout_s=s.position_timeout_s)


def parse_crazyflie_config(text: str, overrides: list[str] = (), source: str = "crazyflie config") -> CrazyflieConfig:
    return parse_config(text, overrides, source, CrazyflieConfig)


def load_crazyflie_config(path: str | Path | None, overrides: list[str] = ()) -> CrazyflieConfig:
    """``crazyflie.toml`` (None: every default) after ``--set`` overrides; ConfigError on bad input."""
    return load_config(path, overrides, CrazyflieConfig, "crazyflie")

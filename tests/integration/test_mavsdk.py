"""Conformance: MAVSDK (an independent MAVLink implementation, its C++ core) flies a vehicle of
the simulated fleet (world/emulators/mavsim.py) through arm, takeoff, offboard velocity setpoints and
land, unchanged, as it would fly PX4 SITL."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from tests.conftest import free_udp_port
from world.emulators.mavsim import PX4_MODES, Fleet

pytestmark = pytest.mark.integration


async def _wait(pred, timeout_s: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not pred():
        if loop.time() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


async def _fly_with_mavsdk() -> None:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.plugins.offboard import VelocityNedYaw

    gcs = free_udp_port()
    async with Fleet(np.zeros((1, 3)), gcs_port=gcs) as fleet:
        v = fleet.vehicles[0]
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as drone:
            await drone.add_any_connection(f"udpin://127.0.0.1:{gcs}")
            system = await drone.first_autopilot(timeout_s=30.0)
            assert system is not None, "MAVSDK found no autopilot"
            action, offboard = ActionAsync(system), OffboardAsync(system)
            await action.set_takeoff_altitude(3.0)
            await action.arm()
            assert v.armed
            await action.takeoff()
            await _wait(lambda: v.behaviour == "hold" and v.q[2] < -2.8, 30.0, "takeoff to 3 m")
            assert v.custom_mode == PX4_MODES["LOITER"]
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))  # stream before the switch
            await offboard.start()
            assert v.custom_mode == PX4_MODES["OFFBOARD"] and v.behaviour == "offboard"
            north0 = float(v.q[0])
            for _ in range(60):  # 3 s at 20 Hz: 2 m/s north
                await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
                await asyncio.sleep(0.05)
            assert v.q[0] - north0 > 2.0, f"moved only {v.q[0] - north0:.2f} m north"
            assert abs(v.v[0] - 2.0) < 0.5
            await offboard.stop()
            assert v.behaviour == "hold"
            await action.land()
            await _wait(lambda: not v.armed and v.behaviour == "ground", 30.0, "landing and auto-disarm")
            assert abs(v.q[2]) < 1e-9
            assert v.setpoints >= 40


def test_mavsdk_flies_a_simulated_px4_vehicle():
    asyncio.run(asyncio.wait_for(_fly_with_mavsdk(), 120.0))

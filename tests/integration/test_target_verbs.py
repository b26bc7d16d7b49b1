"""The two virtual-target verbs: `swarm-bridge target` (fixed points or timed waypoints, no simulator)
and `swarm target SCENARIO` (the scenario's own paths), both publishing TargetPose over Zenoh."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from bridges.target import WaypointPath, parse_point, read_waypoints


def test_waypoints_interpolate_hold_and_give_the_segment_velocity(tmp_path):
    f = tmp_path / "path.csv"
    f.write_text("# t_s, x, y\n0, 0, 0\n\n10, 10, 20   # a comment\n20, 10, 20\n")
    path = read_waypoints(str(f))
    assert path.active(0.0) and not path.active(-0.1)
    assert np.allclose(path.position(5.0), [5.0, 10.0])
    assert np.allclose(path.velocity(5.0), [1.0, 2.0])
    assert np.allclose(path.position(30.0), [10.0, 20.0]) and np.allclose(path.velocity(30.0), [0.0, 0.0])
    fixed = parse_point("1.5,-2,3")
    assert isinstance(fixed, WaypointPath) and np.allclose(fixed.position(99.0), [1.5, -2.0, 3.0])


@pytest.mark.parametrize("text, says", [
    ("0,0,0\n1,1\n", "the same width on every row"),
    ("0,0,0\n0,1,1\n", "times must increase"),
    ("0,a,0\n", "expected t_s,x,y[,z] numbers"),
    ("# nothing\n", "no waypoint"),
])
def test_bad_waypoint_files_are_one_line_errors_naming_the_line(tmp_path, text, says):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ValueError, match=re.escape(says)):
        read_waypoints(str(f))
    r = subprocess.run([sys.executable, "-m", "bridges.cli", "target", "--waypoints", str(f)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and says in r.stderr, r.stderr


def _listen(ep: str, run: str, got: list, stop: threading.Event) -> threading.Thread:
    import asyncio

    async def go() -> None:
        async with Transport(make_config("client", [ep])) as tr:
            tr.subscribe(proto.target_sub(run), lambda k, b: got.append(proto.decode("target", b, None, dim=2)))
            while not stop.is_set():
                await asyncio.sleep(0.05)

    t = threading.Thread(target=lambda: asyncio.run(go()), daemon=True)
    t.start()
    return t


@pytest.mark.integration
@pytest.mark.parametrize("verb", ["bridge", "scenario"])
def test_both_verbs_publish_target_poses_on_the_run(router, tmp_path, verb):
    run = f"tv{verb}"
    got: list = []
    stop = threading.Event()
    t = _listen(router, run, got, stop)
    time.sleep(1.0)
    cmd = ([sys.executable, "-m", "bridges.cli", "target", "--at", "3,4"] if verb == "bridge" else
           [sys.executable, "-m", "world.cli.swarm", "target", "ch2_sine"])
    r = subprocess.run(cmd + ["--connect", router, "--run", run, "--rate-hz", "20", "--duration", "3"],
                       capture_output=True, text=True, timeout=120)
    stop.set()
    t.join(timeout=10)
    assert r.returncode == 0, r.stderr
    assert "published" in r.stdout
    poses = [m for m in got if m is not None]
    assert len(poses) >= 10, (len(got), r.stdout)
    if verb == "bridge":
        assert all(np.allclose(m.pos_m, [3.0, 4.0]) and m.target == 0 for m in poses)

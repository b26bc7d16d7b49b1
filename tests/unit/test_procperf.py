"""The processes engine's per-tick plumbing: spatial process groups, the loop hand-over, the
world's command wait, start-up progress, message validation."""

from __future__ import annotations

import asyncio
import math
import threading

import numpy as np
import pytest

from agent import protocol as proto
from agent.cli import parse_ids
from agent.runtime.transport import Transport, Wake
from world.engines.launch import spatial_groups, ids_arg


def _spread(q: np.ndarray, groups: list[list[int]]) -> float:
    """Mean over groups of the area of the group's bounding box."""
    return float(np.mean([np.prod(np.ptp(q[g], axis=0)) for g in groups]))


def test_spatial_groups_cover_every_agent_once_and_are_compact():
    q = np.random.default_rng(3).uniform(0.0, 90.0, size=(120, 2))
    groups = spatial_groups(120, 30, q)
    assert [len(g) for g in groups] == [30, 30, 30, 30]
    assert sorted(sum(groups, [])) == list(range(120))
    by_id = spatial_groups(120, 30)
    assert by_id == [list(range(a, a + 30)) for a in range(0, 120, 30)]
    # Four quadrants of the square: a quarter of the area each, vs the whole square by id.
    assert _spread(q, groups) < 0.3 * _spread(q, by_id)


def test_spatial_groups_respect_the_size_bound_for_uneven_counts():
    q = np.random.default_rng(1).uniform(0.0, 50.0, size=(103, 3))
    groups = spatial_groups(103, 10, q)
    assert max(len(g) for g in groups) <= 10 and len(groups) == 11
    assert sorted(sum(groups, [])) == list(range(103))
    assert spatial_groups(5, 1, q[:5]) == [[0], [1], [2], [3], [4]]


@pytest.mark.parametrize("ids", [[0], [0, 1, 2], [0, 1, 2, 7, 9, 10], [3, 5, 7], list(range(50))])
def test_ids_argument_round_trips_through_the_agent_cli(ids):
    assert parse_ids(ids_arg(ids)) == ids
    assert ids_arg([0, 1, 2, 7, 9, 10]) == "0-2,7,9-10"


def test_wake_returns_true_when_set_and_false_on_timeout():
    async def main():
        w = Wake()
        w.set()  # nobody waiting: nothing is kept
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        assert await w.wait(0.05) is False
        assert loop.time() - t0 >= 0.04
        loop.call_later(0.01, w.set)
        assert await w.wait(5.0) is True

    asyncio.run(main())


def test_callbacks_from_threads_run_on_the_loop_in_order_with_few_wakeups():
    """Zenoh threads hand samples over through one deque; a burst costs one loop wake-up."""

    async def main():
        tr = Transport()
        tr.open()
        loop = asyncio.get_running_loop()
        got: list[tuple[str, int]] = []
        on_loop: list[bool] = []
        wakeups = [0]
        real = loop.call_soon_threadsafe

        def counting(cb, *args):
            wakeups[0] += 1
            return real(cb, *args)

        loop.call_soon_threadsafe = counting  # type: ignore[method-assign]
        main_thread = threading.get_ident()

        def deliver(name: str, i: int) -> None:
            got.append((name, i))
            on_loop.append(threading.get_ident() == main_thread)

        def burst(name: str) -> None:
            for i in range(500):
                tr._to_loop(deliver, name, i)

        threads = [threading.Thread(target=burst, args=(n,)) for n in "ab"]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        while len(got) < 1000:
            await asyncio.sleep(0.01)
        del loop.call_soon_threadsafe
        tr.close()
        return got, on_loop, wakeups[0]

    got, on_loop, wakeups = asyncio.run(main())
    assert all(on_loop) and len(got) == 1000
    for name in "ab":  # each thread's items in the order it handed them over
        assert [i for n, i in got if n == name] == list(range(500))
    assert wakeups < 1000


def test_scan_checks_every_float_in_nested_messages():
    ok = proto.Obs(1, 0, 0.0, [1.0, 2.0], [0.0, 0.0], [1, 2], [proto.TargetSeen(0, [1.0, 1.0], [0.0, 0.0])],
                   [proto.ObstacleSeen([3.0, 3.0], 2.0)])
    assert proto._scan(ok) is None
    for bad in (proto.Obs(1, 0, math.nan, [1.0, 2.0], [0.0, 0.0], [], [], []),
                proto.Obs(1, 0, 0.0, [1.0, 2.0], [0.0, 0.0], [], [proto.TargetSeen(0, [1.0, math.inf], [0.0, 0.0])], []),
                proto.Obs(1, 0, 0.0, [1.0, 2.0], [0.0, 0.0], [], [], [proto.ObstacleSeen([3.0, 3.0], -math.inf)]),
                proto.State(1, 0, [1.0, 2.0], [0.0, 0.0], proto.TargetEstimate(0, [math.nan, 0.0], [0.0, 0.0], 1, 2))):
        assert proto._scan(bad) == "nonfinite"
        assert proto.decode(bad.__class__.__name__.lower(), proto.encode(bad)) is None
    assert proto._scan(["a", None, 3, [1.0, [2.0]]]) is None and proto._scan(["a", [1.0, [math.nan]]]) == "nonfinite"
    assert proto._scan({"x": 1.0}) is None and proto._scan({"x": math.nan}) == "nonfinite"
    # the two-C-loop path for number lists gives what the element walk gives
    assert proto._scan([1.0, 2e10], phys=True) == "out_of_bounds" and proto._scan([1.0, 2e10]) is None
    assert proto._scan([1, 2**60]) == "out_of_bounds" and proto._scan([1.0, -math.inf]) == "nonfinite"
    assert proto._scan([math.nan, 1.0]) == "nonfinite" and proto._scan([1.0, math.nan]) == "nonfinite"


def test_world_reports_each_new_count_of_agents_up():
    from world.engines.server import WorldServer
    from world.scenario import load_scenario

    sc = load_scenario("ch2_sine", ["swarm.n=3"])
    seen: list[tuple[int, int]] = []

    async def main():
        world = WorldServer(None, sc, "r")  # type: ignore[arg-type]
        loop = asyncio.get_running_loop()
        for j, at in enumerate((0.01, 0.03, 0.05)):
            loop.call_later(at, world._on_alive, proto.alive_key("r", j), True)
        await world.wait_for_agents(5.0, up=lambda k, n: seen.append((k, n)))

    asyncio.run(main())
    assert seen == [(0, 3), (1, 3), (2, 3), (3, 3)]


def test_progress_bar_appears_at_the_first_step_only(capsys):
    from world.runs.single import Bar

    bar = Bar(10, "x", quiet=False)
    assert bar._bar is None  # start-up (before the first step) is outside its clock
    bar(0, 10)
    assert bar._bar is None
    bar(3, 10)
    assert bar._bar is not None and bar._bar.n == 3
    bar(10, 10)
    bar.close()
    up = Bar(4, "agents up", quiet=False, unit="agent", from_zero=True)
    up(0, 4)  # start-up shows from its first report, 0 of 4
    assert up._bar is not None and up._bar.n == 0
    up(3, 4)
    assert up._bar.n == 3
    up.close()
    quiet = Bar(10, "x", quiet=True)
    quiet(5, 10)
    assert quiet._bar is None

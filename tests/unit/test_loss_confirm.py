"""The world's loss detection (world/engines/server.py): a vanished liveliness token is a loss
only once it has stayed gone ``process.loss_confirm_s``; a token back sooner is a blip."""


from agent import protocol as proto
from world.engines.server import WorldServer
from world.scenario import load_scenario

RUN = "lossconfirm"


def _world(confirm_s: float) -> WorldServer:
    sc = load_scenario("ch2_sine", ["swarm.n=4", f"process.loss_confirm_s={confirm_s}"])
    world = WorldServer(tr=None, sc=sc, run=RUN)
    for j in range(4):
        world._on_alive(proto.alive_key(RUN, j), True)
    world._tick = 7
    return world


async def test_a_token_back_within_the_window_is_a_blip_not_a_loss():
    world = _world(confirm_s=30.0)
    world._on_alive(proto.alive_key(RUN, 2), False)
    assert 2 not in world.alive and world.lost == {}  # out of the tick at once, not reported
    world._tick = 9
    world._on_alive(proto.alive_key(RUN, 2), True)
    assert 2 in world.alive and world.lost == {} and world.blips == {2: 1}
    world.confirm_losses()
    counts = world.message_counts()
    assert "lost_agents" not in counts and counts["deaths"] == [] and counts["liveliness_blips"] == {"2": 1}


async def test_a_token_that_stays_gone_is_lost_at_the_tick_it_vanished():
    world = _world(confirm_s=0.05)
    world._on_alive(proto.alive_key(RUN, 1), False)
    world._tick = 12  # the world stepped on meanwhile
    assert await world._wait(lambda: 1 in world.lost, 30.0)
    assert world.lost == {1: 7} and world.blips == {}
    world._on_alive(proto.alive_key(RUN, 1), True)  # back later: re-admitted, still counted as lost
    assert world.readmitted == {1: 12}
    assert [d["id"] for d in world.deaths()] == [1] and world.deaths()[0]["t_s"] == 7 * world.sc.sim.dt_s


async def test_the_end_of_the_run_confirms_what_is_still_gone():
    world = _world(confirm_s=30.0)
    world._on_alive(proto.alive_key(RUN, 3), False)
    world.confirm_losses()
    assert world.lost == {3: 7}
    assert world.message_counts()["lost_agents"] == {"3": 7}


async def test_a_second_disappearance_after_a_blip_is_judged_on_its_own():
    world = _world(confirm_s=0.05)
    world._on_alive(proto.alive_key(RUN, 0), False)
    world._on_alive(proto.alive_key(RUN, 0), True)   # the first one's timer must not confirm the second
    world._tick = 20
    world._on_alive(proto.alive_key(RUN, 0), False)
    assert await world._wait(lambda: 0 in world.lost, 30.0)
    assert world.lost == {0: 20} and world.blips == {0: 1}


async def test_an_injected_fault_is_reported_at_once():
    world = _world(confirm_s=30.0)
    world.death_causes[2] = "fault 0 (freeze at t = 0.1 s): frozen (SIGSTOP); its lease ran out"
    world._on_alive(proto.alive_key(RUN, 2), False)
    assert world.lost == {2: 7}
    world._on_alive(proto.alive_key(RUN, 2), True)
    assert world.readmitted == {2: 7} and world.blips == {}

"""Wire schema: roundtrips, validation (drop and count, never raise), cells, key builders."""

from __future__ import annotations

import math

import msgspec
import pytest
import zenoh
from hypothesis import given, strategies as st

from agent import protocol as p
from agent.protocol import (
    Belief, Cmd, Control, DropCounter, Obs, ObstacleSeen, State, TargetEstimate,
    TargetSeen, Truth, decode, encode,
)
from agent.control.consensus import ConsensusValues
from agent.partition.messages import Cand, SggpRound

EST = TargetEstimate(target=1, pos_m=[5.0, -2.0], vel_mps=[0.5, 0.0], stamp_tick=9, source=4)

SAMPLES = [
    ("obs", Obs(tick=10, id=3, t_s=1.0, pos_m=[1.0, 2.0], vel_mps=[0.1, -0.2], links=[1, 4],
                targets=[TargetSeen(target=1, pos_m=[5.0, -2.0], vel_mps=[0.5, 0.0])],
                obstacles=[ObstacleSeen(center_m=[0.0, 3.0], radius_m=1.5)])),
    ("state", State(tick=10, id=3, pos_m=[1.0, 2.0, 0.5], vel_mps=[0.0, 0.0, 0.0], target=EST)),
    ("state", State(tick=10, id=3, pos_m=[1.0, 2.0], vel_mps=[0.0, 0.0], target=None)),
    ("consensus", ConsensusValues(tick=10, id=3, round=2, values=[0.5, 1.5, 3.0])),
    ("sggp", SggpRound(tick=10, id=3, round=0, msgs=[Cand(3, 0, 2.5, 3, -1)], more=True)),
    ("cmd", Cmd(tick=10, id=3, accel_mps2=[0.3, -0.1])),
    ("belief", Belief(tick=10, id=3, com_m=[1.0, 1.0], n_neighbors=2, target=EST, dropped=1,
                      extra={"d_i": 0.25})),
    ("truth", Truth(tick=10, t_s=1.0, ids=[3, 4], pos_m=[[1.0, 2.0], [3.0, 4.0]],
                    vel_mps=[[0.0, 0.0], [1.0, 1.0]], targets=[[5.0, -2.0, 0.5, 0.0]])),
    ("ctl", Control(kind="stop", tick=10)),
]


@pytest.mark.parametrize("kind,msg", SAMPLES, ids=[f"{k}-{type(m).__name__}" for k, m in SAMPLES])
def test_roundtrip(kind, msg):
    drops = DropCounter()
    data = encode(msg)
    assert p.CHANNELS[kind].encode(msg) == data
    assert decode(kind, data, drops) == msg
    assert drops.total == 0


def test_messages_are_tagged_arrays():
    raw = msgspec.msgpack.decode(encode(Cmd(tick=1, id=2, accel_mps2=[0.0, 0.0], group=0)))
    assert raw == ["Cmd", 1, 2, [0.0, 0.0], 0]


def test_each_nbr_channel_decodes_only_its_own_type():
    state, rnd, sggp = SAMPLES[1][1], SAMPLES[3][1], SAMPLES[4][1]
    assert isinstance(decode("state", encode(state)), State)
    assert isinstance(decode("consensus", encode(rnd)), ConsensusValues)
    drops = DropCounter()
    assert decode("state", encode(rnd), drops) is None            # a round on the state channel
    assert decode("consensus", encode(sggp), drops) is None       # another channel's round
    assert decode("sggp", encode(state), drops) is None
    assert drops.by_reason == {"state": {"undecodable": 1}, "consensus": {"undecodable": 1},
                               "sggp": {"undecodable": 1}}
    assert p.round_channel("state") is p.CHANNELS["state"]
    assert p.round_channel("consensus") is p.CHANNELS["consensus"]
    assert p.round_channel("cmd") is None and p.round_channel("nope") is None


def test_round_channels_are_registered_once_by_their_owner():
    class Other(p.Values):
        pass

    assert p.ROUND_CHANNELS["consensus"] is ConsensusValues
    p.register_round("consensus", ConsensusValues)        # the same registration again: a no-op
    with pytest.raises(ValueError, match="already registered"):
        p.register_round("consensus", Other)
    with pytest.raises(ValueError, match="reserved"):
        p.register_round("cmd", Other)
    with pytest.raises(TypeError):
        p.register_round("x", State)                       # not a round message
    with pytest.raises(ValueError):
        p.register_round("a/b", Other)                     # not a key chunk


@pytest.mark.parametrize("payload", [b"", b"\xff\x00\x01", b"garbage", None, 42,
                                     encode(Cmd(tick=1, id=2, accel_mps2=[0.0])),  # wrong type
                                     msgspec.msgpack.encode(["Obs", 1, 2]),       # truncated
                                     msgspec.msgpack.encode(["Obs", "x", 2, 0.0, [], [], [], [], []])])
def test_undecodable_dropped_and_counted(payload):
    drops = DropCounter()
    assert decode("obs", payload, drops) is None
    assert drops.counts == {"obs": 1}
    assert drops.by_reason == {"obs": {"undecodable": 1}}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("kind,make", [
    ("obs", lambda b: Obs(1, 2, 0.0, [b, 0.0], [0.0, 0.0], [], [], [])),
    ("obs", lambda b: Obs(1, 2, b, [0.0, 0.0], [0.0, 0.0], [], [], [])),
    ("obs", lambda b: Obs(1, 2, 0.0, [0.0, 0.0], [0.0, 0.0], [],
                          [TargetSeen(1, [0.0, b], [0.0, 0.0])], [])),
    ("obs", lambda b: Obs(1, 2, 0.0, [0.0, 0.0], [0.0, 0.0], [], [], [ObstacleSeen([0.0, 0.0], b)])),
    ("state", lambda b: State(1, 2, [0.0, 0.0], [0.0, 0.0],
                              TargetEstimate(1, [0.0, 0.0], [b, 0.0], 1, 2))),
    ("consensus", lambda b: ConsensusValues(1, 2, 0, [1.0, b])),
    ("sggp", lambda b: SggpRound(1, 2, 0, [Cand(2, 0, b, 2, -1)], False)),
    ("belief", lambda b: Belief(1, 2, [0.0, 0.0], 0, None, 0, {"q": b})),
    ("truth", lambda b: Truth(1, 0.0, [2], [[0.0, b]], [[0.0, 0.0]], [])),
    ("cmd", lambda b: Cmd(1, 2, [b, 0.0])),
])
def test_nonfinite_anywhere_dropped(kind, make, bad):
    drops = DropCounter()
    assert decode(kind, encode(make(bad)), drops) is None
    assert drops.by_reason == {kind: {"nonfinite": 1}}


def test_wrong_tick_dropped():
    drops = DropCounter()
    msg = encode(Cmd(tick=5, id=2, accel_mps2=[0.0, 0.0]))
    assert decode("cmd", msg, drops, expect_tick=lambda k: k == 5) is not None
    assert decode("cmd", msg, drops, expect_tick=lambda k: k == 6) is None
    assert decode("cmd", msg, drops, expect_tick=lambda k: 1 / 0) is None  # raising predicate
    assert drops.by_reason == {"cmd": {"wrong_tick": 2}}


def test_unknown_id_dropped_sender_links_and_relay_source():
    known = {1, 2, 3}
    drops = DropCounter()
    ok = Obs(1, 2, 0.0, [0.0, 0.0], [0.0, 0.0], [1, 3], [], [])
    assert decode("obs", encode(ok), drops, known_ids=known) == ok
    bad = [
        ("obs", Obs(1, 9, 0.0, [0.0, 0.0], [0.0, 0.0], [1], [], [])),        # sender
        ("obs", Obs(1, 2, 0.0, [0.0, 0.0], [0.0, 0.0], [1, 9], [], [])),     # link set
        ("state", State(1, 2, [0.0, 0.0], [0.0, 0.0],
                        TargetEstimate(1, [0.0, 0.0], [0.0, 0.0], 1, 9))),   # relay source
        ("truth", Truth(1, 0.0, [2, 9], [[0.0, 0.0]] * 2, [[0.0, 0.0]] * 2, [])),
    ]
    for kind, msg in bad:
        assert decode(kind, encode(msg), drops, known_ids=known) is None
    assert drops.counts == {"obs": 2, "state": 1, "truth": 1}
    assert drops.by_reason["obs"] == {"unknown_id": 2}


def test_count_as_and_snapshot():
    drops = DropCounter()
    decode("state", b"junk", drops, count_as="all")
    decode("state", b"junk", drops, count_as="all")
    decode("state", b"junk", drops)
    assert drops.counts == {"all": 2, "state": 1}
    assert drops.as_dict() == {"counts": {"all": 2, "state": 1},
                               "by_reason": {"all": {"undecodable": 2}, "state": {"undecodable": 1}}}
    assert drops.total == 3


def test_decode_without_counter_and_unknown_kind():
    assert decode("obs", b"junk") is None
    with pytest.raises(KeyError):
        decode("nope", b"")


# --------------------------------------------------------------------------- cells

def test_cell_of_floor_division_negative_and_3d():
    assert p.cell_of([0.0, 0.0], 10.0) == (0, 0)
    assert p.cell_of([9.99, 10.0], 10.0) == (0, 1)
    assert p.cell_of([-0.01, -10.0], 10.0) == (-1, -1)
    assert p.cell_of([-10.01, 25.0, 3.0], 10.0) == (-2, 2, 0)
    with pytest.raises(ValueError):
        p.cell_of([0.0, 0.0], 0.0)
    with pytest.raises(ValueError):
        p.cell_of([math.nan, 0.0], 1.0)


def test_cells_covering_counts_and_negatives():
    assert p.cells_covering([5.0, 5.0], 1.0, 10.0) == {(0, 0)}
    c = p.cells_covering([0.5, -0.5], 1.0, 1.0)
    assert c == {(x, y) for x in (-1, 0, 1) for y in (-2, -1, 0)}
    c3 = p.cells_covering([-5.0, 5.0, 5.0], 9.0, 10.0)
    assert len(c3) == 27 and (-2, -1, -1) in c3 and (0, 1, 0) in c3
    assert p.cells_covering([-1.0, -1.0], 0.0, 1.0) == {(-1, -1)}
    assert len(p.cells_covering([-5.0, 5.0, 0.0], 9.0, 10.0)) == 18  # z: [-9, 9] -> 2 cells


@given(st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=3),
       st.floats(1.0, 100.0), st.floats(0.0, 3.0), st.data())
def test_cells_covering_contains_every_point_of_the_box(pos, side, hw_over_side, data):
    hw = hw_over_side * side  # keep the box a few cells wide (realistic, and fast)
    cells = p.cells_covering(pos, hw, side)
    pt = [data.draw(st.floats(x - hw, x + hw)) for x in pos]
    assert p.cell_of(pt, side) in cells
    assert p.cell_of(pos, side) in cells
    if side >= hw:
        assert len(cells) <= 3 ** len(pos)


# --------------------------------------------------------------------------- keys

def test_key_builders():
    assert p.obs_key("r1", 3) == "swarm/r1/agent/3/obs"
    assert p.cmd_key("r1", 3) == "swarm/r1/agent/3/cmd"
    assert p.belief_key("r1", 3) == "swarm/r1/agent/3/belief"
    assert p.nbr_key("r1", (3, -2), 7, "state") == "swarm/r1/nbr/3_-2/7/state"
    assert p.nbr_key("r1", (3, -2, 0), 7, "cf") == "swarm/r1/nbr/3_-2_0/7/cf"
    assert p.nbr_cell_sub("r1", (3, -2), "state") == "swarm/r1/nbr/3_-2/*/state"
    assert p.all_key("r1", 7, "state") == "swarm/r1/all/7/state"
    assert p.all_sub("r1", "state") == "swarm/r1/all/*/state"
    assert p.alive_key("r1", 7) == "swarm/r1/alive/7"
    assert p.alive_sub("r1") == "swarm/r1/alive/*"
    assert p.truth_key("r1") == "swarm/r1/world/truth"
    assert p.ctl_key("r1") == "swarm/r1/ctl"
    assert p.hist_key("r1", 7, "state", 42) == "swarm/r1/hist/7/state/42/0"
    assert p.hist_key("r1", 7, "consensus", 42, 39) == "swarm/r1/hist/7/consensus/42/39"
    assert p.parse_hist_key(p.hist_key("r1", 7, "consensus", 42, 39)) == ("consensus", 42, 39)
    assert p.parse_hist_key("swarm/r1/hist/7/state/42") is None
    assert p.hist_queryable("r1", 7) == "swarm/r1/hist/7/**"


def test_keys_are_valid_and_subscriptions_match():
    pub = p.nbr_key("r", (3, -2), 7, "state")
    for k in (pub, p.nbr_cell_sub("r", (3, -2), "state"), p.hist_queryable("r", 1),
              p.alive_sub("r"), p.all_sub("r", "q")):
        assert str(zenoh.KeyExpr(k)) == k  # canonical
    assert zenoh.KeyExpr(p.nbr_cell_sub("r", (3, -2), "state")).intersects(pub)
    assert not zenoh.KeyExpr(p.nbr_cell_sub("r", (3, -1), "state")).intersects(pub)
    assert not zenoh.KeyExpr(p.nbr_cell_sub("r", (3, -2), "cf")).intersects(pub)
    assert zenoh.KeyExpr(p.hist_queryable("r", 7)).intersects(p.hist_key("r", 7, "state", 3))
    assert zenoh.KeyExpr(p.alive_sub("r")).intersects(p.alive_key("r", 12))
    any_ch = p.nbr_cell_sub("r", (3, -2), "*")
    assert any_ch == "swarm/r/nbr/3_-2/*/*" and zenoh.KeyExpr(any_ch).intersects(pub)
    assert p.all_sub("r", "*") == "swarm/r/all/*/*"


def test_key_parsers():
    assert p.parse_nbr_key(p.nbr_key("r", (3, -2, 0), 7, "cf")) == ("r", (3, -2, 0), 7, "cf")
    assert p.parse_nbr_key("swarm/r/agent/3/obs") is None
    assert p.parse_nbr_key("swarm/r/nbr/x_y/7/cf") is None
    assert p.alive_id(p.alive_key("r", 12)) == 12
    assert p.alive_id("swarm/r/alive/x") is None
    assert p.parse_cell(p.render_cell((-4, 0, 9))) == (-4, 0, 9)


@pytest.mark.parametrize("call", [
    lambda: p.obs_key("a/b", 1), lambda: p.obs_key("", 1), lambda: p.obs_key("r*", 1),
    lambda: p.obs_key("r", -1), lambda: p.obs_key("r", "3"), lambda: p.obs_key("r", True),
    lambda: p.nbr_key("r", (), 1, "state"), lambda: p.nbr_key("r", (0, 0), 1, "a/b"),
    lambda: p.hist_key("r", 1, "state", -3), lambda: p.hist_key("r", 1, "state", 3, -1), lambda: p.nbr_key("r", (0, 0), 1, "*"),
    lambda: p.all_key("r", 1, "*"), lambda: p.nbr_cell_sub("r", (0,), "**"),
])
def test_bad_key_parts_rejected(call):
    with pytest.raises(ValueError):
        call()


def test_truth_and_obs_carry_predators_and_stay_readable_without_them():
    """Chapter 5 added optional trailing fields; a message without them still decodes."""
    t = decode("truth", encode(Truth(3, 0.1, [0], [[0.0, 0.0]], [[0.0, 0.0]], [], [[80.0, 1.0, -40.0, 0.0], []])))
    assert t.predators == [[80.0, 1.0, -40.0, 0.0], []]
    legacy = msgspec.msgpack.encode(["Truth", 3, 0.1, [0], [[0.0, 0.0]], [[0.0, 0.0]], []])
    assert decode("truth", legacy).predators == []
    o = decode("obs", msgspec.msgpack.encode(["Obs", 1, 2, 0.0, [0.0, 0.0], [0.0, 0.0], [], [], []]))
    assert o.predators == [] and o.episode == 0


def test_handshake_mismatch_names_what_differs():
    from agent.protocol import PROTOCOL_VERSION, handshake_mismatch

    assert handshake_mismatch("abc", PROTOCOL_VERSION, "abc", PROTOCOL_VERSION) == ""
    assert handshake_mismatch("", 0, "xyz", PROTOCOL_VERSION) == ""  # a world that does not check
    assert "protocol version" in handshake_mismatch("abc", PROTOCOL_VERSION + 1, "abc", PROTOCOL_VERSION)
    assert "agent config hash xyz here, abc at the world" in handshake_mismatch("abc", PROTOCOL_VERSION, "xyz",
                                                                                 PROTOCOL_VERSION)


def test_a_config_mismatch_names_the_keys_that_differ_with_both_values():
    from agent.config import config_fields
    from agent.protocol import PROTOCOL_VERSION, config_differences, handshake_mismatch
    from world.scenario import load_scenario
    from world.to_agent import agent_config

    world = config_fields(agent_config(load_scenario("ch2_sine")))
    here = config_fields(agent_config(load_scenario("ch2_sine", ["sim.dt_s=0.05", "control.c1_mt=4.0"])))
    assert config_differences(here, world, "at the world") == (
        "control.c1_mt = 4.0 here, 3.0 at the world; dt_s = 0.05 here, 0.002 at the world")
    assert config_differences(world, world, "at the world") == ""
    line = handshake_mismatch("abc", PROTOCOL_VERSION, "xyz", PROTOCOL_VERSION, world, here, "at agent 1")
    assert line.startswith("agent config hash xyz here, abc at agent 1 (control.c1_mt = 4.0 here, 3.0 at agent 1; "
                           "dt_s = 0.05 here, 0.002 at agent 1): every machine must run"), line
    many = {f"k{i}": "1" for i in range(9)}
    assert config_differences(many, {}, "there").endswith("; and 3 more")

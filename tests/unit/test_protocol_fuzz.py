"""Property tests of the decode edge (hypothesis; a few seconds): every decoder takes any bytes
without raising, valid messages pass unchanged and bit-identical, and whatever is accepted is
finite, in bounds, of the run's dimension, from the id its key names and not from the future.
The large bounded run is `swarm bench --fuzz` (bench/fuzz.py)."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from agent import protocol as p
from agent.control.consensus import ConsensusValues
from agent.protocol import Cmd, DropCounter, Obs, ObstacleSeen, State, TargetEstimate, TargetSeen, Truth, decode, encode
from bench import fuzz

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

N, DIM = 8, 2
ids = st.integers(0, N - 1)
ticks = st.integers(0, 10**6)
coord = st.floats(-1e4, 1e4, allow_nan=False)
vec = st.lists(coord, min_size=DIM, max_size=DIM)
estimates = st.none() | st.builds(TargetEstimate, st.integers(0, 3), vec, vec, ticks, ids)
states = st.builds(State, ticks, ids, vec, vec, estimates)
obses = st.builds(Obs, ticks, ids, st.floats(0, 1e9), vec, vec, st.lists(ids, max_size=N),
                  st.lists(st.builds(TargetSeen, st.integers(0, 3), vec, vec), max_size=3),
                  st.lists(st.builds(ObstacleSeen, vec, st.floats(0.1, 10)), max_size=3))
cmds = st.builds(Cmd, ticks, ids, vec, st.integers(-1, 3))
rounds = st.builds(ConsensusValues, ticks, ids, st.integers(0, 5),
                   st.lists(st.floats(-1e100, 1e100, allow_nan=False), min_size=1, max_size=4))
truths = st.integers(0, N).flatmap(lambda n: st.builds(
    Truth, ticks, st.floats(0, 1e5), st.just(list(range(n))), st.lists(vec, min_size=n, max_size=n),
    st.lists(vec, min_size=n, max_size=n), st.lists(st.lists(coord, min_size=2 * DIM, max_size=2 * DIM), max_size=2)))
VALID = {"state": states, "obs": obses, "cmd": cmds, "consensus": rounds, "truth": truths}
CHECKS = dict(dim=DIM, known_ids=range(N))


def _key_id(msg) -> int | None:
    return getattr(msg, "id", None)


@pytest.mark.parametrize("kind", sorted(VALID))
@FAST
@given(data=st.data())
def test_valid_messages_pass_every_check_unchanged_and_bit_identical(kind, data):
    msg = data.draw(VALID[kind])
    wire = encode(msg)
    drops = DropCounter()
    got = decode(kind, wire, drops, key_id=_key_id(msg), max_tick=msg.tick, **CHECKS)
    assert got == msg and drops.total == 0
    assert encode(got) == wire


@pytest.mark.parametrize("kind", sorted(p.CHANNELS))
@FAST
@given(payload=st.binary(max_size=200))
def test_any_bytes_decode_or_are_counted_never_raise(kind, payload):
    drops = DropCounter()
    msg = decode(kind, payload, drops, **CHECKS)
    assert (msg is None) == (drops.total == 1)
    if msg is not None:
        assert p._scan(msg) is None and p._dims_ok(msg, DIM)


any_value = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=3) | st.binary(max_size=3),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=2), inner, max_size=3),
    max_leaves=12)


@pytest.mark.parametrize("kind", sorted(VALID))
@FAST
@given(data=st.data())
def test_one_element_replaced_is_rejected_with_a_reason_or_accepted_clean(kind, data):
    """Structure-aware mutation: one element of a valid message becomes anything msgpack holds."""
    msg = data.draw(VALID[kind])
    tree = msgspec.msgpack.decode(encode(msg))
    mut = fuzz.Mutator(0)
    slots = mut._slots(tree)
    path = data.draw(st.sampled_from(slots))
    parent = tree
    for k in path[:-1]:
        parent = parent[k]
    parent[path[-1]] = data.draw(any_value)
    drops = DropCounter()
    got = decode(kind, msgspec.msgpack.encode(tree), drops, key_id=_key_id(msg), **CHECKS)
    if got is None:
        assert drops.total == 1 and set(drops.by_reason[kind]) <= set(p.DROP_REASONS)
    else:
        assert drops.total == 0 and p._scan(got) is None and p._dims_ok(got, DIM)
        assert all(math.isfinite(v) for v in got.pos_m if isinstance(v, float)) if hasattr(got, "pos_m") else True


bad_float = st.sampled_from([math.nan, math.inf, -math.inf])


@FAST
@given(states, bad_float, st.integers(0, 1), st.sampled_from(["pos_m", "vel_mps"]))
def test_nan_or_inf_in_any_position_or_velocity_is_nonfinite(msg, bad, i, name):
    vals = list(getattr(msg, name))
    vals[i] = bad
    drops = DropCounter()
    assert decode("state", encode(msgspec.structs.replace(msg, **{name: vals})), drops, **CHECKS) is None
    assert drops.by_reason == {"state": {"nonfinite": 1}}


@FAST
@given(states, st.floats(p.MAX_ABS_PHYS * 1.01, 1e300), st.booleans())
def test_a_position_beyond_the_bound_is_out_of_bounds(msg, big, neg):
    drops = DropCounter()
    bad = msgspec.structs.replace(msg, pos_m=[-big if neg else big, 0.0])
    assert decode("state", encode(bad), drops, **CHECKS) is None
    assert drops.by_reason == {"state": {"out_of_bounds": 1}}


def test_bounds_of_other_floats_and_of_ints():
    drops = DropCounter()
    ok = ConsensusValues(1, 2, 0, [1e149, -1e149])         # Q values and round states may be large
    assert decode("consensus", encode(ok), drops) == ok
    assert decode("consensus", encode(ConsensusValues(1, 2, 0, [1e151])), drops) is None
    assert decode("state", encode(State(2**53 + 1, 2, [0.0, 0.0], [0.0, 0.0])), drops) is None
    assert decode("state", encode(State(-(2**63), 2, [0.0, 0.0], [0.0, 0.0])), drops) is None
    assert drops.by_reason == {"consensus": {"out_of_bounds": 1}, "state": {"out_of_bounds": 2}}
    wall = Obs(10**12, 1, 1.8e9, [0.0, 0.0], [0.0, 0.0], [], [], [])  # a 1 kHz wall-clock tick and time
    assert decode("obs", encode(wall), drops) == wall


@FAST
@given(states, st.integers(0, 5).filter(lambda n: n != DIM))
def test_a_vector_of_another_dimension_is_wrong_dim(msg, n):
    drops = DropCounter()
    bad = msgspec.structs.replace(msg, vel_mps=[0.0] * n)
    assert decode("state", encode(bad), drops, **CHECKS) is None
    assert drops.by_reason == {"state": {"wrong_dim": 1}}
    assert decode("state", encode(bad), drops) is not None  # no dim given: not checked


def test_truth_rows_must_match_ids_and_dim():
    drops = DropCounter()
    good = Truth(1, 0.0, [0, 1], [[0.0, 0.0]] * 2, [[0.0, 0.0]] * 2, [[1.0, 1.0, 0.0, 0.0]], [[], [1.0] * 4])
    assert decode("truth", encode(good), drops, dim=2) == good
    for bad in (msgspec.structs.replace(good, pos_m=[[0.0, 0.0]]),
                msgspec.structs.replace(good, vel_mps=[[0.0, 0.0], [0.0]]),
                msgspec.structs.replace(good, targets=[[1.0, 1.0]]),
                msgspec.structs.replace(good, predators=[[1.0]])):
        assert decode("truth", encode(bad), drops, dim=2) is None
    assert drops.by_reason == {"truth": {"wrong_dim": 4}}


@FAST
@given(states, st.integers(1, 10**12), ids)
def test_future_ticks_and_spoofed_or_unknown_ids(msg, ahead, other):
    drops = DropCounter()
    wire = encode(msg)
    assert decode("state", wire, drops, max_tick=msg.tick - ahead, **CHECKS) is None
    if other != msg.id:
        assert decode("state", wire, drops, key_id=other, **CHECKS) is None
    assert decode("state", encode(msgspec.structs.replace(msg, id=N + ahead)), drops, **CHECKS) is None
    want = {"future_tick": 1, "unknown_id": 1} | ({"spoofed_id": 1} if other != msg.id else {})
    assert drops.by_reason == {"state": want}


def test_stats_and_bridge_status_are_checked_like_channels():
    drops = DropCounter()
    st_ok = p.Stats(3, {}, {}, {}, 0, 0, 0, law={"q": 1.0})
    assert p.decode_stats(msgspec.msgpack.encode(st_ok), drops, known_ids=range(N), key_id=3) == st_ok
    assert p.decode_stats(msgspec.msgpack.encode(st_ok), drops, known_ids=range(N), key_id=4) is None
    assert p.decode_stats(msgspec.msgpack.encode(p.Stats(3, {}, {}, {}, 0, 0, 0, law={"q": math.nan})), drops) is None
    assert p.decode_stats(b"\xc1", drops) is None
    bs = p.BridgeStatus(9, "flying", latency_ms={"p50": math.inf})
    assert p.decode_bridge_status(msgspec.msgpack.encode(bs), drops, known_ids=range(N)) is None
    assert drops.by_reason == {"stats": {"spoofed_id": 1, "nonfinite": 1, "undecodable": 1},
                               "bridge_status": {"nonfinite": 1}}
    assert p.agent_key_id(p.stats_key("r", 3)) == 3 and p.agent_key_id("swarm/r/agent/x/stats") is None
    assert p.bridge_key_id(p.bridge_status_key("r", 5)) == 5 and p.all_key_id(p.all_key("r", 6, "state")) == 6


# --------------------------------------------------------------------------- the node's edge

@pytest.fixture(scope="module")
def rig():
    return fuzz.Rig()


def _state(tick: int, j: int, pos=(1.0, 1.0)) -> bytes:
    return encode(State(tick, j, list(pos), [0.0, 0.0], None))


def test_node_files_neighbour_ticks_up_to_its_horizon_only(rig):
    rig.reset()
    node, host = rig.node, rig.host
    T = fuzz.T
    for tick in (T + 1, T + 2, T + 10**9, T - 1, T - 5):
        host._dispatch(p.nbr_key(fuzz.RUN, (0, 0), 3, "state"), _state(tick, 3), [node])
    assert {k[1] for k in node._inbox} == {T + 1, T - 1}
    assert node.drops.by_reason["state"]["future_tick"] >= 2 and node.drops.by_reason["state"]["late"] >= 1
    # a tick from the future never becomes the newest state (lockstep keeps no "newest": the inbox is it)
    assert max(box[3].tick for box in node._inbox.values() if 3 in box) == T + 1


def test_node_counts_a_sender_that_is_not_the_key_and_an_obs_for_another_agent(rig):
    rig.reset()
    node, host = rig.node, rig.host
    before = dict(node.drops.by_reason.get("state", {}))
    host._dispatch(p.nbr_key(fuzz.RUN, (0, 0), 3, "state"), _state(fuzz.T, 4), [node])  # key says 3
    host._on_all(p.all_key(fuzz.RUN, 5, "state"), _state(fuzz.T, 6))
    assert node.drops.by_reason["state"]["spoofed_id"] == before.get("spoofed_id", 0) + 1
    assert node.drops.by_reason["all"]["spoofed_id"] >= 1 and not node._inbox
    node._on_obs(p.obs_key(fuzz.RUN, fuzz.ME), encode(Obs(fuzz.T + 1, 3, 0.0, [0.0, 0.0], [0.0, 0.0], [], [], [])))
    assert node.obs_queue.empty() and node.drops.by_reason["obs"]["spoofed_id"] >= 1


def test_realtime_horizon_is_stale_ticks_and_unbounded_before_the_first_obs(rig):
    from dataclasses import replace

    node = rig.node
    saved = node.s
    try:
        node.s = replace(saved, clock="realtime")
        node.tick = node._last_obs_tick = 50
        assert node._horizon() == 50 + saved.stale_ticks
        node.tick = node._last_obs_tick = -2
        assert node._horizon() == math.inf
    finally:
        node.s = saved
        rig.reset()


finite_or_not = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([math.nan, math.inf, 1e300, -1e12])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(1, N - 1), finite_or_not, finite_or_not, finite_or_not), min_size=1, max_size=6))
def test_a_node_tick_on_whatever_neighbours_sent_gives_a_finite_command(rig, sent):
    """Neighbour states with NaN, inf or huge positions and velocities: each is rejected at the
    edge or is finite, and the node's law (multi-CoM, a real Node.step) commands a finite u."""
    import asyncio

    rig.reset()
    for j, x, y, v in sent:
        payload = msgspec.msgpack.encode(["State", fuzz.T, j, [x, y], [v, 0.0], None])
        rig.host._dispatch(p.nbr_key(fuzz.RUN, (0, 0), j, "state"), payload, [rig.node])
    kept = [m for (ch, t, _), box in rig.node._inbox.items() if ch == "state" for m in box.values()]
    assert all(p._scan(m) is None for m in kept)                 # no NaN, inf or 1e300 got in
    assert asyncio.run(rig.probe())                               # a real tick on them
    cmd = decode("cmd", rig.tr.last[p.cmd_key(fuzz.RUN, fuzz.ME)], None, dim=DIM)
    assert cmd is not None and cmd.tick == fuzz.T and all(abs(a) <= p.MAX_ABS_PHYS for a in cmd.accel_mps2)
    rig.reset()


def test_fuzz_harness_small_run_has_no_crash_and_counts_every_payload():
    reports = fuzz.run_fuzz(300, seed=1, channels=("state", "cf", "maf", "consensus", "cmd", "mocap", "mavlink"),
                            probe_every=100, log=None)
    for r in reports:
        assert r.crashes == 0, r.crash_examples
        assert r.invariant_violations == 0 and r.invalid_sent == 0
        assert r.accepted > 0 and r.rejected
        counted = r.accepted + r.ignored + sum(r.rejected.values())
        if r.channel != "mavlink":  # a datagram may be refused and also delay the next valid one
            assert counted >= r.payloads
    state = next(r for r in reports if r.channel == "state")
    assert {"undecodable", "future_tick", "spoofed_id"} <= set(state.rejected) and state.probes == 3
    assert next(r for r in reports if r.channel == "maf").probes == 3    # MAF rounds consumed by the law


# --------------------------------------------------------------------------- bridges' inputs

@FAST
@given(st.lists(any_value, max_size=5), any_value)
def test_mocap_frames_of_anything_never_raise(bodies, t):
    from bridges.mocap_config import MocapConfig
    from bridges.mocap_source import parse_frame
    from bridges.mocap_track import MocapCore

    core = MocapCore(msgspec.convert(dict(type="mock", map={"a": 0}, dt_s=0.02), MocapConfig))
    frame = parse_frame(["frame", t, bodies])
    out = core.frame(*frame) if frame is not None else core.frame(1.8e9, bodies)
    for o in out:
        assert decode("obs", encode(o), None, dim=2) is not None
    assert parse_frame(t) is None or isinstance(t, list)


def test_bridge_refuses_commands_from_the_future_and_bad_positions():
    from types import SimpleNamespace

    from bridges.mavlink import local_position
    from bridges.safety import Limits, check_cmd

    kw = dict(own_id=1, dim=2, now_tick=100, last_tick=99, limits=Limits())
    assert check_cmd([0.0, 0.0], 1, 101, **kw) is None
    assert check_cmd([0.0, 0.0], 1, 102, **kw) == "future_tick"
    assert check_cmd([0.0, 0.0], 1, 10**12, **kw) == "future_tick"
    pos = SimpleNamespace(x=1.0, y=2.0, z=-1.0, vx=0.0, vy=0.0, vz=0.0)
    assert [list(v) for v in local_position(pos)] == [[1.0, 2.0, -1.0], [0.0, 0.0, 0.0]]
    assert local_position(SimpleNamespace(**{**pos.__dict__, "vy": math.nan})) == "nonfinite_position"
    assert local_position(SimpleNamespace(**{**pos.__dict__, "x": 3e38})) == "out_of_bounds_position"


def _drive_maf(reply_action: int) -> tuple[np.ndarray, int]:
    """Agent 0's MAF rounds (Algorithm 4) with neighbours 3 and 5; 3 answers ``reply_action``."""
    from types import SimpleNamespace

    from agent.core.graph import Edges
    from agent.learning.params import LearningParams
    from agent.learning.predator import MafMsg, _PredatorAvoidance

    x = SimpleNamespace(n_out=1, ids=np.array([0, 3, 5]), tick=7)
    gen = _PredatorAvoidance()._maf(x, Edges.star(2), np.array([1]), LearningParams())
    ex = next(gen)
    try:
        while True:
            got = {3: MafMsg(7, 3, ex.round, reply_action, False), 5: MafMsg(7, 5, ex.round, 2, False)}
            ex = gen.send([{j: m for j, m in got.items() if j in (ex.expect[0] or [])}])
    except StopIteration as stop:
        return stop.value


def test_maf_ignores_an_action_outside_the_table_instead_of_raising():
    assert _drive_maf(2)[0].tolist() == [2]          # both neighbours chose 2: agent 0 follows
    for bad in (4, 99, -2, 2**53):                   # not an action of a 4-action table
        act, _ = _drive_maf(bad)
        assert act.tolist() == [1]                   # a tie of its own 1 and neighbour 5's 2: it keeps 1

"""bridges/ros2 pure cores: rmw_zenoh keys, graph tokens, attachment, type hashes, CDR drops,
conversions, the config and the robot driving core."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from agent import protocol as proto
from agent.config import ConfigError
from bridges.ros2 import convert, wire
from bridges.ros2.config import CMD_TYPES, POSE_TYPES, parse_ros2_config
from bridges.ros2.drive import RobotCore, command_msg, yaw_of
from tests.ros2_peer import USED_TYPES, write_messages_dir

# rmw_zenoh docs/design.md (Jazzy): the std_msgs/String hash and a talker's tokens, verbatim.
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
DESIGN_PUB_TOKEN = ("@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/"
                    f"%chatter/std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,")
DESIGN_SUB_TOKEN = ("@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/"
                    f"%chatter/std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,")


def test_ros2_string_hash_equals_rmw_zenoh_design_doc():
    assert wire.type_hash("std_msgs/msg/String") == STRING_HASH
    assert wire.data_key(0, "/chatter", "std_msgs/msg/String") == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"


def test_ros2_every_type_hash_equals_rosbags_and_the_independent_sdk(tmp_path):
    """Ours (rosbags' typestore) and zenoh-ros2-sdk's own RIHS01 code, from .msg texts, agree."""
    from rosbags.typesys import Stores, get_typestore
    from zenoh_ros2_sdk import message_registry
    from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive

    used = set(CMD_TYPES.values()) | set(POSE_TYPES.values()) | {
        "geometry_msgs/msg/PoseArray", "visualization_msgs/msg/MarkerArray", "tf2_msgs/msg/TFMessage",
        "diagnostic_msgs/msg/DiagnosticArray", "std_msgs/msg/String"}
    assert used <= set(USED_TYPES)
    ts = get_typestore(Stores.ROS2_JAZZY)
    root = write_messages_dir(tmp_path)
    message_registry._registry = None
    try:
        reg = message_registry.get_registry(str(root))
        for t in sorted(used):
            text = (root / (t + ".msg")).read_text()
            sdk = get_type_hash(t, text, load_dependencies_recursive(t, text, reg))
            assert wire.type_hash(t) == ts.hash_rihs01(t) == sdk, t
    finally:
        message_registry._registry = None


def test_ros2_graph_tokens_match_the_design_doc_format():
    assert wire.endpoint_token(0, "8b20917502ee955ac4476e0266340d5c", 0, 10, "MP", "/", "talker", "/chatter",
                               "std_msgs/msg/String", "::,7:,:,:,,") == DESIGN_PUB_TOKEN
    assert wire.endpoint_token(0, "aac3178e146ba6f1fc6e6a4085e77f21", 0, 10, "MS", "/", "listener", "/chatter",
                               "std_msgs/msg/String") == DESIGN_SUB_TOKEN
    assert wire.node_token(3, "ab", 0, "/swarm", "swarmsense") == "@ros2_lv/3/ab/0/0/NN/%/%swarm/swarmsense"
    t = wire.parse_token(wire.endpoint_token(0, "z", 0, 11, "MP", "/swarm", "n", "/swarm/agent0/odom",
                                             "nav_msgs/msg/Odometry"))
    assert (t["kind"], t["topic"], t["namespace"], t["dds_type"]) == ("MP", "/swarm/agent0/odom", "/swarm",
                                                                      "nav_msgs::msg::dds_::Odometry_")
    assert wire.parse_token("@ros2_lv/0/z/0/0/XX/%/%/n") is None
    assert wire.parse_data_key("0/swarm/poses/geometry_msgs::msg::dds_::PoseArray_/RIHS01_x") == \
        (0, "/swarm/poses", "geometry_msgs::msg::dds_::PoseArray_", "RIHS01_x")
    assert wire.parse_data_key("swarm/r/world/truth") is None


def test_ros2_attachment_layout_is_the_sdks():
    from zenoh_ros2_sdk.attachment import Attachment

    gid = bytes(range(16))
    b = wire.attachment(7, 1_700_000_000_123_456_789, gid)
    assert len(b) == 33 and b[16] == 16
    a = Attachment.from_bytes(b)
    assert (a.sequence_id, a.timestamp_ns, a.gid) == (7, 1_700_000_000_123_456_789, gid)
    assert wire.parse_attachment(b) == (7, 1_700_000_000_123_456_789, gid)
    assert wire.parse_attachment(b[:-1]) is None and wire.parse_attachment(None) is None


def test_ros2_humble_and_bad_names_are_one_line_refusals():
    assert "Jazzy or later" in wire.humble_refusal(wire.HUMBLE_HASH)
    assert wire.humble_refusal(STRING_HASH) is None
    for ns, name in (("/swarm", "1bad"), ("/swarm", "a//b"), ("swarm", "x"), ("/swarm", "a b")):
        with pytest.raises(ValueError):
            wire.full_name(ns, name)
    assert wire.full_name("/swarm", "poses") == "/swarm/poses"
    assert wire.full_name("/swarm", "/tf") == "/tf"
    assert wire.full_name("/", "poses") == "/poses"
    with pytest.raises(ValueError, match="unknown ROS 2 message type"):
        wire.type_hash("geometry_msgs/msg/Nope")


@pytest.mark.parametrize("text, says", [
    ('[ros]\ndistro = "humble"', "use Jazzy or later"),
    ('[ros]\ndistro = "iron"', "ros.distro"),
    ('[ros]\nnamespace = "swarm"', "ros.namespace"),
    ('[publish]\nposes = "9poses"', "publish.poses"),
    ('[publish]\nhzz = 3', "did you mean publish.hz"),
    ('[publish]\nhz = 0', "publish.hz"),
    ('[target]\ntopic = "goal pose"', "target.topic"),
    ('[[robots]]\nid = 0\ncmd_topic = "/r/cmd_vel"\npose_topic = "/r/odom"\ncmd_type = "joy"', "robots[0].cmd_type"),
    ('[[robots]]\nid = 0\ncmd_topic = "/r/cmd_vel"\npose_topic = "/r/odom"\n'
     '[[robots]]\nid = 0\ncmd_topic = "/s/cmd_vel"\npose_topic = "/s/odom"', "same agent id"),
    ('[safety]\nfence_min_m = [0.0, 0.0]', "both fence corners"),
])
def test_ros2_config_errors_name_the_key(text, says):
    with pytest.raises(ConfigError, match=None) as e:
        parse_ros2_config(text)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_ros2_cdr_decode_counts_malformed_and_fuzz_never_raises():
    s = convert.Snapshot(1.5, 3, [0, 1], np.array([[0.0, 1.0], [2.0, 3.0]]), np.zeros((2, 2)))
    good = wire.encode(convert.pose_array(s, "world"), "geometry_msgs/msg/PoseArray")
    drops = wire.Drops()
    for bad in (b"", b"\x00", b"\x00\x01\x00\x00", b"\x01\x00\x00\x00" + good[4:], good[:-3], b"\x00\x01\x00\x00" + b"\xff" * 64):
        assert wire.decode(bad, "geometry_msgs/msg/PoseArray", drops, "/t") is None
    assert drops["/t:malformed"] == 6
    rng = np.random.default_rng(5)
    for t, payload in (("geometry_msgs/msg/PoseStamped", wire.encode(
            wire.store().types["geometry_msgs/msg/PoseStamped"](header=convert.pose_array(s, "w").header,
                                                                 pose=convert.pose_array(s, "w").poses[0]),
            "geometry_msgs/msg/PoseStamped")), ("nav_msgs/msg/Odometry", wire.encode(
                convert.odometries(s, "world")[0][1], "nav_msgs/msg/Odometry"))):
        for _ in range(2000):
            b = bytearray(payload)
            for _ in range(int(rng.integers(1, 8))):
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
            if rng.random() < 0.3:
                b = b[: int(rng.integers(len(b)))]
            wire.decode(bytes(b), t, drops, "/f")   # None or a message; never an exception
    assert drops["/f:malformed"] > 0


def test_ros2_target_from_a_pose_stamped_is_what_swarm_bridge_target_sends():
    T = wire.store().types
    ps = T["geometry_msgs/msg/PoseStamped"](header=T["std_msgs/msg/Header"](stamp=convert.stamp(0.0), frame_id="world"),
                                            pose=T["geometry_msgs/msg/Pose"](
                                                position=T["geometry_msgs/msg/Point"](x=12.5, y=-3.0, z=0.0),
                                                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    tp = convert.target_from_pose(ps, 0, 2, 100, 1.5)
    assert tp == proto.TargetPose(100, 0, 1.5, [12.5, -3.0], [0.0, 0.0])
    assert proto.decode("target", proto.encode(tp), dim=2) == tp
    ps.pose.position.x = math.nan
    assert convert.target_from_pose(ps, 0, 2, 100, 1.5) is None


def test_ros2_stamps_round_trip_to_the_nanosecond():
    for t in (0.0, 0.002, 1.25, 3.999999999, 1_766_000_000.123456):
        st = convert.stamp(t)
        assert 0 <= st.nanosec < 1_000_000_000
        assert abs(convert.time_s(st) - t) <= 1e-9 * max(1.0, t) * 2


def _odom(x, y, vx, vy, yaw=0.0):
    T = wire.store().types
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    s = convert.Snapshot(0.0, 0, [0], np.array([[x, y]]), np.array([[vx, vy]]))
    od = convert.odometries(s, "world")[0][1]
    od.pose.pose.orientation = q
    return od


def _cmd(tick, u, id=0):
    return proto.encode(proto.Cmd(tick, id, list(u)))


def _core(cmd_type="twist", **kw):
    cfg = parse_ros2_config("[safety]\ncmd_timeout_s = 0.5\nmax_speed_mps = 2.0\nmax_accel_mps2 = 3.0")
    return RobotCore(0, cmd_type, "odometry", 2, 0.02, cfg.limits, cfg.safety, **kw)


def test_ros2_robot_core_integrates_u_into_a_velocity_and_brakes_on_timeout_and_death():
    core = _core()
    assert core.setpoint(0.0) is None  # no pose yet: nothing to send
    assert core.on_pose(_odom(1.0, 2.0, 0.0, 0.0), "nav_msgs/msg/Odometry", 100.0)
    obs = core.obs(100.0, [], [])
    assert (obs.tick, obs.pos_m, obs.vel_mps) == (5000, [1.0, 2.0], [0.0, 0.0])
    assert core.obs(100.001, [], []) is None  # one obs per tick
    core.on_alive(True, 0.0)
    assert core.on_cmd(_cmd(5000, [1.0, 0.0]), 0.0, 5000)
    assert core.setpoint(0.0) == ("velocity", pytest.approx(np.zeros(3)))  # first setpoint: dt = 0
    kind, v = core.setpoint(0.1)
    assert kind == "velocity" and v.tolist() == pytest.approx([0.1, 0.0, 0.0])
    kind, v = core.setpoint(0.4)  # dt capped at 0.2 s... and within 1 m/s of the measured velocity
    assert v.tolist() == pytest.approx([0.3, 0.0, 0.0])
    assert core.state == "driving"
    kind, v = core.setpoint(0.6)  # 0.6 s since the command > cmd_timeout_s: brake
    assert (kind, v.tolist(), core.state, core.failsafe_s) == ("velocity", [0.0, 0.0, 0.0], "failsafe", 0.6)
    assert core.on_cmd(_cmd(5001, [1.0, 0.0]), 0.7, 5001)
    assert core.setpoint(0.7)[0] == "velocity" and core.state == "driving"
    core.on_alive(False, 0.75)
    assert core.setpoint(0.76)[1].tolist() == [0.0, 0.0, 0.0] and core.state == "failsafe"
    assert core.counts["failsafes"] == 2


def test_ros2_robot_core_refuses_bad_commands_and_applies_the_safety_limits():
    core = _core("accel_stamped")
    core.on_pose(_odom(0.0, 0.0, 2.5, 0.0), "nav_msgs/msg/Odometry", 100.0)
    core.on_alive(True, 0.0)
    for payload, why in ((_cmd(5000, [math.nan, 0.0]), "nonfinite"), (_cmd(5000, [1.0]), "wrong_dim"),
                         (_cmd(5000, [1.0, 0.0], id=1), "wrong_id"), (_cmd(4000, [1.0, 0.0]), "stale"),
                         (b"\x93garbage", "undecodable")):
        assert not core.on_cmd(payload, 0.0, 5000)
        assert core.refused[why] == 1, why
    assert core.on_cmd(_cmd(5000, [10.0, 0.0]), 0.0, 5000)
    kind, a = core.setpoint(0.0)
    # clipped to 3 m/s^2, then over the 2 m/s limit the push along v becomes a brake: -2/s * 0.5 m/s
    assert kind == "accel" and a.tolist() == pytest.approx([-1.0, 0.0, 0.0])
    assert core.limited["accel_limit"] == 1 and core.limited["speed_limit"] == 1


def test_ros2_pose_stamped_velocity_by_finite_difference_and_body_frame_commands():
    T = wire.store().types
    core = RobotCore(0, "twist", "pose_stamped", 2, 0.02, parse_ros2_config("").limits,
                     parse_ros2_config("").safety, velocity_tau_s=1e-9)
    for k in range(3):
        s = convert.Snapshot(0.0, 0, [0], np.array([[0.5 * k, 0.0]]), np.zeros((1, 2)))
        ps = T["geometry_msgs/msg/PoseStamped"](header=convert.pose_array(s, "w").header, pose=convert.pose_array(s, "w").poses[0])
        core.on_pose(ps, "geometry_msgs/msg/PoseStamped", 10.0 + 0.1 * k)
    assert core.vel.tolist() == pytest.approx([5.0, 0.0, 0.0])
    quat = np.array([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)])  # heading +y
    assert yaw_of(quat) == pytest.approx(math.pi / 2)
    tw = command_msg("twist", "velocity", np.array([0.0, 1.0, 0.0]), t_s=0.0, frame_id="world", body_quat=quat)
    assert (tw.linear.x, tw.linear.y) == pytest.approx((1.0, 0.0))  # world +y is the robot's forward
    od = _odom(0.0, 0.0, 1.0, 0.0, yaw=math.pi / 2)   # 1 m/s forward in the child frame, facing +y
    pos, vel, _ = convert.pose_of(od, "nav_msgs/msg/Odometry")
    assert vel.tolist() == pytest.approx([0.0, 1.0, 0.0])
    ts = command_msg("twist_stamped", "velocity", np.array([1.0, 2.0, 0.0]), t_s=2.5, frame_id="world", body_quat=None)
    assert (ts.twist.linear.x, ts.twist.linear.y, ts.header.stamp.sec, ts.header.stamp.nanosec) == (1.0, 2.0, 2, 500_000_000)
    assert msgspec.msgpack.decode(msgspec.msgpack.encode(core.status()))["state"] == "waiting"


@pytest.mark.parametrize("frame_id", ["world", "w", "map_frame_x"])
def test_ros2_fast_cdr_templates_are_byte_equal_to_rosbags(frame_id):
    from bridges.ros2.fastcdr import FastEncoder

    rng = np.random.default_rng(3)
    fe = FastEncoder(frame_id)
    for ids in ([0, 1, 2], [5], list(range(0, 130, 3)), list(range(300))):
        for dim in (2, 3):
            for t in (0.0, 1.234, 17.000000001, 1_766_000_000.5):
                n = len(ids)
                s = convert.Snapshot(t, 0, ids, rng.normal(size=(n, dim)) * 100, rng.normal(size=(n, dim)))
                assert fe.pose_array(s) == wire.encode(convert.pose_array(s, frame_id), "geometry_msgs/msg/PoseArray")
                assert fe.tf_message(s) == wire.encode(convert.tf_message(s, frame_id), "tf2_msgs/msg/TFMessage")
                assert [b for _, b in fe.odometries(s)] == [wire.encode(o, "nav_msgs/msg/Odometry")
                                                           for _, o in convert.odometries(s, frame_id)]


def test_ros2_readme_and_docs_name_every_swarm_bridge_kind():
    """The bridge list in README and docs/ros2.md's mention follow bridges/cli.py's table."""
    from pathlib import Path

    from bridges.cli import KINDS

    root = Path(__file__).resolve().parents[2]
    readme = root.joinpath("README.md").read_text()
    line = readme.split("`swarm-bridge` (", 1)[1].split(")", 1)[0]
    kinds = set(KINDS) | {"mocap"}  # mocap declares its own parser (bridges/mocap.py add_parser)
    assert {k for k in kinds if f"`{k}`" not in line} == set()
    assert "swarm-bridge ros2" in root.joinpath("docs/ros2.md").read_text()


@pytest.mark.parametrize("argv, says", [
    (["--set", "ros.distro='humble'"], "use Jazzy or later"),
    (["--set", "publish.hz=-1"], "publish.hz"),
    (["--config", "/nonexistent/ros2.toml"], "--config"),
    (["--hz", "0"], "--hz"),
])
def test_ros2_cli_bad_input_is_one_line_exit_2(argv, says, capsys):
    from bridges.cli import main

    assert main(["ros2", "--connect", "tcp/127.0.0.1:9", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm-bridge ros2: error:") and says in err and "\n" not in err

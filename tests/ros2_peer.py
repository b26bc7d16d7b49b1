"""The ROS 2 side of the ros2 tests: zenoh-ros2-sdk (ROBOTIS' independent pure-Python rmw_zenoh
implementation), kept offline.

The SDK fetches .msg files with git at run time; here it gets a local messages folder written
from rosbags' Jazzy type store (``typestore.generate_msgdef``), so no test reaches the network.
Its type hashes are its own (computed from those .msg texts by its own code), which is what makes
it an independent check of ours.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

USED_TYPES = ("std_msgs/msg/String", "geometry_msgs/msg/PoseArray", "nav_msgs/msg/Odometry",
              "visualization_msgs/msg/MarkerArray", "tf2_msgs/msg/TFMessage", "diagnostic_msgs/msg/DiagnosticArray",
              "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped",
              "geometry_msgs/msg/AccelStamped")


def write_messages_dir(root: Path, types=USED_TYPES) -> Path:
    """``<pkg>/msg/<Name>.msg`` for ``types`` and everything they use."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    for t in types:
        text, _ = ts.generate_msgdef(t, ros_version=2)
        parts = text.split("=" * 80 + "\n")
        pieces = [(t, parts[0])]
        for part in parts[1:]:
            head, _, body = part.partition("\n")
            assert head.startswith("MSG: ")
            pkg, name = head[5:].strip().split("/")
            pieces.append((f"{pkg}/msg/{name}", body))
        for full, body in pieces:
            pkg, _, name = full.split("/")
            f = root / pkg / "msg" / f"{name}.msg"
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_text(body)
    return root


@contextlib.contextmanager
def sdk_session(endpoint: str, messages_dir: Path):
    """The SDK's shared session connected to ``endpoint`` (tcp/127.0.0.1:PORT), offline; closed
    and reset after (the SDK keeps module-level singletons)."""
    import zenoh_ros2_sdk as sdk
    from zenoh_ros2_sdk import message_registry, session

    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    message_registry._registry = None
    sdk.get_registry(str(messages_dir))
    s = session.ZenohSession.get_instance(host, int(port))
    try:
        yield s
    finally:
        s.close()
        session.ZenohSession._instance = None
        message_registry._registry = None


def wait_for(pred, timeout_s: float = 60.0, what: str = "condition", every_s: float = 0.05):
    """Poll ``pred()`` until it is truthy (returned) or fail after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(every_s)

"""ROS 2 MCAP files (what Foxglove and ``ros2 bag`` open): the same CDR bytes the bridge puts on
the wire (bridges/ros2/wire.py), schemas as ``ros2msg`` text (rosbags' ``generate_msgdef``, the
concatenated definitions rosbag2 writes), messages encoded ``cdr``, profile ``ros2``.

``write_run`` writes one run: per snapshot the PoseArray, each agent's Odometry, the MarkerArray
and /tf at the snapshot's time, and per metrics row a DiagnosticArray; log and publish times are
the simulation time [ns since t = 0].
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any, Iterable, Sequence

from bridges.ros2 import convert, wire
from bridges.ros2.fastcdr import FastEncoder

__all__ = ["McapOut", "write_run"]


class McapOut:
    """An MCAP file open for ROS 2 messages; channels are made on first use."""

    def __init__(self, path: Path) -> None:
        from mcap.writer import CompressionType, Writer

        self._fh = open(path, "wb")
        self._w = Writer(self._fh, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library="swarmsense")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: Counter = Counter()

    def _channel(self, topic: str, ros_type: str) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            sid = self._schemas.get(ros_type)
            if sid is None:
                text, _ = wire.store().generate_msgdef(ros_type, ros_version=2)
                sid = self._schemas[ros_type] = self._w.register_schema(ros_type, "ros2msg", text.encode())
            ch = self._channels[topic] = self._w.register_channel(topic, "cdr", sid)
        return ch

    def write(self, topic: str, ros_type: str, msg: Any, t_ns: int) -> None:
        self.write_bytes(topic, ros_type, wire.encode(msg, ros_type), t_ns)

    def write_bytes(self, topic: str, ros_type: str, payload: bytes, t_ns: int) -> None:
        self._w.add_message(self._channel(topic, ros_type), t_ns, payload, t_ns, sequence=self.counts[topic])
        self.counts[topic] += 1

    def close(self) -> None:
        self._w.finish()
        self._fh.close()

    def __enter__(self) -> McapOut:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_run(path: Path, snapshots: Iterable[convert.Snapshot], metric_rows: Sequence[tuple[float, dict[str, float]]] = (),
              *, namespace: str = "/swarm", frame_id: str = "world", agent_size_m: float = 0.5, link_range_m: float = 0.0,
              obstacles: Sequence[tuple[Sequence[float], float]] = (), name: str = "swarmsense") -> dict[str, int]:
    """The run as ROS 2 messages in ``path``; returns the message count per topic."""
    top = lambda leaf: wire.full_name(namespace, leaf)  # noqa: E731
    fast = FastEncoder(frame_id)
    with McapOut(path) as out:
        for s in snapshots:
            t_ns = int(round(s.t_s * 1e9))
            out.write_bytes(top("poses"), "geometry_msgs/msg/PoseArray", fast.pose_array(s), t_ns)
            for i, od in fast.odometries(s):
                out.write_bytes(top(f"{convert.agent_frame(i)}/odom"), "nav_msgs/msg/Odometry", od, t_ns)
            out.write(top("markers"), "visualization_msgs/msg/MarkerArray",
                      convert.markers(s, frame_id, agent_size_m=agent_size_m, range_m=link_range_m, obstacles=obstacles),
                      t_ns)
            out.write_bytes("/tf", "tf2_msgs/msg/TFMessage", fast.tf_message(s), t_ns)
        for t_s, row in metric_rows:
            out.write("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", convert.diagnostics(t_s, row, name=name),
                      int(round(t_s * 1e9)))
        return dict(out.counts)

"""The bridge's hot messages encoded by writing numbers into a cached CDR template.

A PoseArray of N poses, an agent's Odometry and the /tf of N agents keep the same layout from one
snapshot to the next (the same frame ids, the same sequence lengths); only the numbers change. So
each is encoded once with rosbags, with unique sentinel values where the numbers go, the sentinels'
places are found in the bytes, and every later snapshot copies the template and writes its
positions, velocities and stamps there (numpy). In CDR every float64 sits 8-aligned and every
(u)int32 4-aligned from the end of the 4-byte encapsulation header, so they are slots of a float64
or uint32 view from byte 4. tests/unit/test_ros2_wire.py checks the bytes equal rosbags' own.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from bridges.ros2 import convert, wire

__all__ = ["Template", "FastEncoder"]

_SENT = -1.2345678901234567e250
_SEC0, _NSEC0 = 0x7A5A5A01, 0x3A5A5A01


def _floats(k: int) -> np.ndarray:
    return _SENT * (1.0 + np.arange(k, dtype=np.float64) * 2.0 ** -30)


class Template:
    """One message's bytes with ``k`` float64 slots and ``m`` stamps (sec, nanosec) to fill."""

    def __init__(self, payload: bytes, k: int, m: int) -> None:
        self.payload = payload
        body = len(payload) - 4
        f8 = np.frombuffer(payload, "<f8", count=body // 8, offset=4)
        u4 = np.frombuffer(payload, "<u4", count=body // 4, offset=4)
        where = {v: i for i, v in enumerate(f8.tolist()) if v <= _SENT * 0.99}
        self.fidx = np.array([where[v] for v in _floats(k).tolist()], dtype=np.intp)
        sec = {v: i for i, v in enumerate(u4.tolist())}
        self.sidx = np.array([sec[_SEC0 + 2 * j] for j in range(m)], dtype=np.intp)
        self.nidx = np.array([sec[_NSEC0 + 2 * j] for j in range(m)], dtype=np.intp)

    def fill(self, values: np.ndarray, sec: int, nsec: int) -> bytes:
        b = bytearray(self.payload)
        body = len(b) - 4
        np.frombuffer(b, "<f8", count=body // 8, offset=4)[self.fidx] = values
        u4 = np.frombuffer(b, "<u4", count=body // 4, offset=4)
        u4[self.sidx] = sec & 0xFFFFFFFF
        u4[self.nidx] = nsec
        return bytes(b)


def _stamp_sentinel(j: int):
    T = wire.store().types["builtin_interfaces/msg/Time"]
    return T(sec=_SEC0 + 2 * j, nanosec=_NSEC0 + 2 * j)


def _sec_nsec(t_s: float) -> tuple[int, int]:
    st = convert.stamp(t_s)
    return int(st.sec), int(st.nanosec)


class FastEncoder:
    """PoseArray / Odometry / TFMessage bytes for snapshots, equal to ``wire.encode`` of
    ``convert.pose_array`` / ``odometries`` / ``tf_message``."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        self._cache: dict[tuple, Template] = {}

    def _sentinel_snapshot(self, ids: Sequence[int], per: int) -> convert.Snapshot:
        n = len(ids)
        vals = _floats(n * per).reshape(n, per)
        return convert.Snapshot(0.0, 0, list(ids), vals[:, :3], vals[:, 3:] if per > 3 else np.zeros((n, 3)))

    def _template(self, key: tuple, build) -> Template:
        t = self._cache.get(key)
        if t is None:
            if len(self._cache) > 4096:
                self._cache.clear()
            t = self._cache[key] = build()
        return t

    @staticmethod
    def _xyz(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, np.float64)
        if a.shape[1] == 3:
            return a
        out = np.zeros((len(a), 3))
        out[:, : a.shape[1]] = a
        return out

    def pose_array(self, s: convert.Snapshot) -> bytes:
        n = len(s.ids)

        def build() -> Template:
            sent = self._sentinel_snapshot(s.ids, 3)
            msg = convert.pose_array(sent, self.frame_id)
            msg.header.stamp = _stamp_sentinel(0)
            return Template(wire.encode(msg, "geometry_msgs/msg/PoseArray"), 3 * n, 1)

        t = self._template(("pa", n), build)
        return t.fill(self._xyz(s.q).ravel(), *_sec_nsec(s.t_s))

    def odometries(self, s: convert.Snapshot) -> list[tuple[int, bytes]]:
        q, p = self._xyz(s.q), self._xyz(s.p)
        sec, nsec = _sec_nsec(s.t_s)
        out = []
        for r, i in enumerate(s.ids):
            def build(i=i) -> Template:
                sent = self._sentinel_snapshot([i], 6)
                (_, msg), = convert.odometries(sent, self.frame_id)
                msg.header.stamp = _stamp_sentinel(0)
                return Template(wire.encode(msg, "nav_msgs/msg/Odometry"), 6, 1)

            t = self._template(("od", i), build)
            out.append((int(i), t.fill(np.concatenate([q[r], p[r]]), sec, nsec)))
        return out

    def tf_message(self, s: convert.Snapshot) -> bytes:
        n = len(s.ids)

        def build() -> Template:
            sent = self._sentinel_snapshot(s.ids, 3)
            msg = convert.tf_message(sent, self.frame_id)
            for j, tf in enumerate(msg.transforms):
                tf.header.stamp = _stamp_sentinel(j)
            return Template(wire.encode(msg, "tf2_msgs/msg/TFMessage"), 3 * n, n)

        t = self._template(("tf", tuple(s.ids)), build)
        return t.fill(self._xyz(s.q).ravel(), *_sec_nsec(s.t_s))

    def encode(self, kind: str, s: convert.Snapshot) -> Any:
        return getattr(self, kind)(s)

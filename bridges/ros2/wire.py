"""rmw_zenoh's wire format (ROS 2 Jazzy and later), pure: no session, no clock.

* Data key: ``<domain>/<topic without the leading />/<dds type>/<RIHS01 type hash>``, e.g.
  ``0/swarm/poses/geometry_msgs::msg::dds_::PoseArray_/RIHS01_af0c...``.
* Payload: CDR, little endian, with the 4-byte encapsulation header (``rosbags`` writes and
  reads it; the message classes come from its Jazzy type store).
* Attachment on every sample: sequence number (int64 LE), source timestamp [ns] (int64 LE), one
  length byte (16), the publisher's 16-byte gid. rmw_zenoh subscribers drop a sample without it.
* Graph: liveliness tokens ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/
  <namespace>/<node>[/<topic>/<dds type>/<hash>/<qos>]`` with kind NN (node), MP (publisher), MS
  (subscription); names with ``/`` written as ``%``; ``/`` alone (the root namespace, the
  default enclave) is ``%``.
* Humble's rmw_zenoh writes ``TypeHashNotSupported`` where the hash goes and cannot talk to
  Jazzy or later: such keys are refused (`humble_refusal`).
"""

from __future__ import annotations

import re
import struct
from collections import Counter
from functools import lru_cache
from typing import Any

__all__ = ["ADMIN", "HUMBLE_HASH", "QOS_DEFAULT", "QOS_TF", "Drops", "attachment", "data_key", "dds_type",
           "decode", "encode", "endpoint_token", "full_name", "humble_refusal", "is_token", "known", "mangle", "node_token",
           "parse_attachment", "parse_data_key", "parse_token", "store", "type_hash"]

ADMIN = "@ros2_lv"
HUMBLE_HASH = "TypeHashNotSupported"
QOS_DEFAULT = "::,10:,:,:,,"
"""rmw_zenoh's QoS string for the default profile (reliable, volatile, keep last 10)."""
QOS_TF = "::,100:,:,:,,"
"""tf2's /tf publisher profile (keep last 100)."""

_NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$|^/$")
_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@lru_cache(maxsize=1)
def store():
    """rosbags' ROS 2 Jazzy type store (message classes, CDR, RIHS01 hashes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def is_token(name: str) -> bool:
    """A ROS 2 name segment (node name, frame id): ``[A-Za-z_][A-Za-z0-9_]*``."""
    return bool(_TOKEN.match(name))


def known(ros_type: str) -> bool:
    return ros_type in store().types


@lru_cache(maxsize=None)
def type_hash(ros_type: str) -> str:
    """RIHS01 hash of ``pkg/msg/Name`` (REP 2011), as rmw_zenoh puts it in keys and tokens."""
    if not known(ros_type):
        raise ValueError(f"unknown ROS 2 message type {ros_type!r}")
    return store().hash_rihs01(ros_type)


def dds_type(ros_type: str) -> str:
    """``geometry_msgs/msg/PoseArray`` -> ``geometry_msgs::msg::dds_::PoseArray_``."""
    parts = ros_type.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(_TOKEN.match(p) for p in parts):
        raise ValueError(f"not a ROS 2 message type name: {ros_type!r} (want pkg/msg/Name)")
    return f"{parts[0]}::msg::dds_::{parts[2]}_"


def full_name(namespace: str, name: str) -> str:
    """The fully qualified topic: ``name`` if absolute, else under ``namespace``; ValueError with
    one line if either breaks ROS 2's naming rules (segments ``[A-Za-z_][A-Za-z0-9_]*``)."""
    if not _NAME.match(namespace):
        raise ValueError(f"namespace {namespace!r}: want '/' or /seg[/seg...] of letters, digits, _")
    fq = name if name.startswith("/") else (namespace.rstrip("/") + "/" + name)
    if fq == "/" or not _NAME.match(fq):
        raise ValueError(f"topic {name!r}: want seg[/seg...] of letters, digits and _ (each not starting with a digit)")
    return fq


def mangle(name: str) -> str:
    return "%" if name in ("", "/") else name.replace("/", "%")


def data_key(domain: int, topic_fq: str, ros_type: str) -> str:
    return f"{int(domain)}/{topic_fq.lstrip('/')}/{dds_type(ros_type)}/{type_hash(ros_type)}"


def parse_data_key(key: str) -> tuple[int, str, str, str] | None:
    """``(domain, /topic, dds type, hash)`` of a data key, None if it is not one."""
    parts = key.split("/")
    if len(parts) < 4 or not parts[0].isdigit() or "::dds_::" not in parts[-2]:
        return None
    return int(parts[0]), "/" + "/".join(parts[1:-2]), parts[-2], parts[-1]


def humble_refusal(hash_part: str) -> str | None:
    """One line if a key or token comes from ROS 2 Humble (no type hashes), else None."""
    if hash_part == HUMBLE_HASH:
        return ("a ROS 2 Humble rmw_zenoh peer (TypeHashNotSupported) cannot talk to this bridge: "
                "use ROS 2 Jazzy or later")
    return None


def node_token(domain: int, zid: str, node_id: int, namespace: str, node: str) -> str:
    return f"{ADMIN}/{int(domain)}/{zid}/{node_id}/{node_id}/NN/%/{mangle(namespace)}/{node}"


def endpoint_token(domain: int, zid: str, node_id: int, entity_id: int, kind: str, namespace: str, node: str,
                   topic_fq: str, ros_type: str, qos: str = QOS_DEFAULT) -> str:
    if kind not in ("MP", "MS"):
        raise ValueError(f"endpoint kind {kind!r}: MP or MS")
    return (f"{ADMIN}/{int(domain)}/{zid}/{node_id}/{entity_id}/{kind}/%/{mangle(namespace)}/{node}/"
            f"{mangle(topic_fq)}/{dds_type(ros_type)}/{type_hash(ros_type)}/{qos}")


def parse_token(key: str) -> dict[str, Any] | None:
    """A graph token's parts (kind, node, namespace, topic, dds type, hash), None if malformed."""
    p = key.split("/")
    if len(p) < 9 or p[0] != ADMIN or p[5] not in ("NN", "MP", "MS", "SS", "SC"):
        return None
    out: dict[str, Any] = {"domain": p[1], "zid": p[2], "kind": p[5], "namespace": p[7].replace("%", "/"),
                           "node": p[8]}
    if p[5] != "NN":
        if len(p) < 13:
            return None
        out.update(topic="/" + p[9].replace("%", "/").lstrip("/"), dds_type=p[10], hash=p[11], qos=p[12])
    return out


_ATT = struct.Struct("<qqB")


def attachment(seq: int, t_ns: int, gid: bytes) -> bytes:
    if len(gid) != 16:
        raise ValueError("gid: 16 bytes")
    return _ATT.pack(seq, t_ns, 16) + gid


def parse_attachment(b: bytes | None) -> tuple[int, int, bytes] | None:
    if b is None or len(b) != _ATT.size + 16 or b[16] != 16:
        return None
    seq, t_ns, _ = _ATT.unpack_from(b)
    return seq, t_ns, bytes(b[17:])


class Drops(Counter):
    """Inbound ROS 2 samples dropped, by ``"<topic>:<reason>"``; never raises."""

    def add(self, topic: str, reason: str) -> None:
        self[f"{topic}:{reason}"] += 1


def encode(msg: Any, ros_type: str) -> bytes:
    return bytes(store().serialize_cdr(msg, ros_type))


def decode(payload: bytes, ros_type: str, drops: Drops | None = None, topic: str = "") -> Any | None:
    """A CDR payload as ``ros_type``, None (counted as ``malformed``) if it does not parse: short,
    wrong header, big endian garbage, trailing bytes all count."""
    try:
        if len(payload) < 4 or payload[0] != 0 or payload[1] not in (0, 1):
            raise ValueError("encapsulation header")
        return store().deserialize_cdr(payload, ros_type)
    except Exception:
        if drops is not None:
            drops.add(topic, "malformed")
        return None

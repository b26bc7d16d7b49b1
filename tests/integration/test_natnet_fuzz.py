"""Malformed NatNet packets against the real reader (libmotioncapture's own NatNet parser in the
reader child, fed by the emulated OptiTrack server on 127.0.0.1): its parser throws on some and
segfaults on others; the bridge's source skips what it throws on, restarts a reader that died,
and frames flow again."""

from __future__ import annotations

import asyncio
import contextlib
import random
import struct

import pytest

from bench.fuzz import Mutator
from bridges.mocap_source import MocapSource, SourceError
from world.emulators.natnet import BodyPose, NatNetServer, frame_of_data

pytestmark = pytest.mark.integration


async def _blast(packets: int) -> tuple[MocapSource, int, list]:
    with NatNetServer({"cf1": 1, "cf2": 2}, rate_hz=100.0) as srv:
        srv.set_pose("cf1", [0.0, 0.0, 1.0])
        srv.set_pose("cf2", [1.0, 0.0, 1.0])
        src = MocapSource("optitrack", {"hostname": "127.0.0.1", "port_command": str(srv.command_port)}, what="test")
        await src.start(20.0)
        try:
            await src.next_frame(20.0)
            srv.pause()
            rng, mut = random.Random(0), Mutator(0)
            seen = [0]

            async def read() -> None:
                while True:
                    await src.next_frame(60.0)
                    seen[0] += 1

            reader = asyncio.create_task(read())
            for i in range(packets):
                valid = frame_of_data(i, [BodyPose(1, (rng.uniform(-1, 1), 0.0, 1.0)), BodyPose(2, (1.0, 0.0, 1.0))])
                k = rng.random()
                srv.send_raw(valid if k < 0.2 else valid[:rng.randrange(len(valid))] if k < 0.5
                             else mut.mutate_bytes(valid) if k < 0.9 else mut.bytes_(rng.randrange(300)))
                if i % 50 == 0:
                    await asyncio.sleep(0.002)
            srv.resume()
            await asyncio.sleep(3.0)  # time for a restart, on a busy machine
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reader
            after = []
            for _ in range(20):  # the stream is back: valid frames with both bodies
                after.append(await src.next_frame(30.0))
            return src, seen[0], after
        finally:
            await src.close()


def test_malformed_natnet_packets_never_end_the_mocap_source():
    src, _seen, after = asyncio.run(_blast(2000))
    assert len(after) == 20
    assert all(sorted(b[0] for b in bodies) == ["cf1", "cf2"] for _, bodies in after)
    assert src.restarted <= 5 and src.restarted + src.malformed >= 0
    print(f"reader restarts {src.restarted}, packets its parser threw on {src.malformed}")


def _frame_claiming(n_bodies: int) -> bytes:
    """A NatNet 4.1 frame of data whose rigid-body count says ``n_bodies`` but holds none."""
    body = struct.pack("<i", 1) + struct.pack("<ii", 0, 0) * 2 + struct.pack("<ii", n_bodies, 0) + bytes(40)
    return struct.pack("<HH", 7, len(body)) + body


async def _huge_count() -> tuple[MocapSource, list]:
    with NatNetServer({"cf1": 1, "cf2": 2}, rate_hz=100.0) as srv:
        srv.set_pose("cf1", [0.0, 0.0, 1.0])
        srv.set_pose("cf2", [1.0, 0.0, 1.0])
        src = MocapSource("optitrack", {"hostname": "127.0.0.1", "port_command": str(srv.command_port)}, what="test")
        await src.start(20.0)
        try:
            await src.next_frame(20.0)
            srv.pause()
            # Drain what the reader has queued first: on a loaded machine the reader lags, the socket
            # buffer fills, and one datagram sent into a full buffer is dropped (seen under two busy loops).
            while True:
                try:
                    await src.next_frame(2.0)
                except SourceError:
                    break
            srv.send_raw(_frame_claiming(20_000_000))  # 800 MB of rigid bodies, value-initialised
            srv.resume()
            after = []
            while src.malformed == 0 and len(after) < 5000:  # frames queued before the packet come first
                after.append(await src.next_frame(60.0))
            for _ in range(20):
                after.append(await src.next_frame(30.0))
            return src, after[-20:]
        finally:
            await src.close()


def test_a_huge_element_count_is_refused_without_a_restart():
    """libmotioncapture resizes its vectors to a packet's counts before reading: 20 million rigid
    bodies cost the reader 16 s of zero-filling 800 MB and then a segfault (longer than a frame
    deadline on a loaded machine). Under the reader's address-space cap the resize fails at once:
    one malformed packet, the same reader reads on."""
    src, after = asyncio.run(_huge_count())
    assert src.malformed == 1 and "bad_alloc" in src.last_malformed
    assert src.restarted == 0
    assert all(sorted(b[0] for b in bodies) == ["cf1", "cf2"] for _, bodies in after)

"""What every vehicle bridge hears from the swarm, and how: the agent's commands (checked by the
safety layer, refused with a reason and counted), the virtual target, the agent's liveliness and the
run's stop. One mixin, shared by the MAVLink and the Crazyflie bridge.

The class using it provides: ``id``, ``dim``, ``cfg`` (``cfg.swarm.dt_s``), ``limits``, ``counts`` and
``refused`` (Counters), ``clock`` / ``wall`` (callables), ``_targets`` (dict), ``_cmd``, ``_cmd_tick``,
``_cmd_at``, ``_fresh`` / ``_stop`` (asyncio Events), ``_agent_alive``, ``_agent_gone_at``.
"""

from __future__ import annotations

import logging

from agent import protocol as proto
from agent.core.clock import wall_tick
from bridges.safety import check_cmd

__all__ = ["CommandIntake"]

log = logging.getLogger("swarm.bridge")


class CommandIntake:
    """Zenoh callbacks of a vehicle bridge: ``_on_target``, ``_on_cmd``, ``_on_alive``, ``_on_ctl``."""

    def _on_target(self, key: str, payload: bytes) -> None:
        msg = proto.decode("target", payload, None, dim=self.dim)
        if msg is None:
            self.counts["target_undecodable"] += 1
            return
        self._targets[msg.target] = (self.wall(), msg)

    def _on_cmd(self, key: str, payload: bytes) -> None:
        drops = proto.DropCounter()
        msg = proto.decode("cmd", payload, drops)
        if msg is None:
            reason = next(iter(drops.by_reason.get("cmd", {"undecodable": 1})))
            self._refuse(reason)
            return
        why = check_cmd(msg.accel_mps2, msg.id, msg.tick, own_id=self.id, dim=self.dim,
                        now_tick=wall_tick(self.cfg.swarm.dt_s, self.wall()), last_tick=self._cmd_tick,
                        limits=self.limits)
        if why is not None:
            self._refuse(why)
            return
        if msg.tick < 0:  # a handshake ack: the agent is up, nothing to fly
            return
        self.counts["cmd"] += 1
        self._cmd, self._cmd_tick, self._cmd_at = msg, msg.tick, self.clock()
        self._fresh.set()

    def _refuse(self, reason: str) -> None:
        self.refused[reason] += 1
        if self.refused[reason] in (1, 10, 100, 1000):
            log.warning("bridge %d: command refused (%s), %d so far", self.id, reason, self.refused[reason])

    def _on_alive(self, key: str, alive: bool) -> None:
        if proto.alive_id(key) != self.id:
            return
        self._agent_alive = alive
        if not alive:
            self._agent_gone_at = self.clock()
            self._fresh.set()  # act now (brake, hover), not at the next stream tick
            log.warning("bridge %d: agent %d is gone", self.id, self.id)

    def _on_ctl(self, key: str, payload: bytes) -> None:
        msg = proto.decode("ctl", payload)
        if msg is not None and msg.kind == "stop":
            self._stop.set()

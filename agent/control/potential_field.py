"""Single-sensor potential-field tracker (Section 2.1, equations 2.6-2.11), 2-D.

The sensor is velocity-commanded in the dissertation; on the double-integrator world
(2.18) the law returns the acceleration that reaches the commanded velocity in one
step, u = (p_r - p) / dt (the position then moves with (p + p_r) / 2, half a step late);
``control.velocity_command = "exact"`` returns u = 2 (p_r - p) / dt, which moves the
position by exactly p_r dt.

Heading branch: (2.10) takes the principal ``arcsin``, which puts theta_r within
+-pi/2 of phi (the sensor always moves towards the target). (2.6) is equivalent to
(2.7)-(2.8) only with the branch whose along-q_rt component has the sign of
||p_mt|| cos(theta_mt - phi) + lambda1 ||q_rt||, the along component of (2.6). We take
that branch; it differs from the printed one only when the target comes at the sensor
faster than lambda1 ||q_rt|| (e.g. a sensor on the target while the target heads into
the left half-plane, where the principal branch would mirror the velocity).
"""

from __future__ import annotations

import numpy as np

from agent.control.law import LawBase

__all__ = ["potential_field_velocity", "potential_field_accel", "POTENTIAL_FIELD_LAWS"]


def potential_field_velocity(
    q_r: np.ndarray, q_mt: np.ndarray, p_mt: np.ndarray, lambda1: float, p_max: float | None,
    target_speed: np.ndarray | None = None,
) -> np.ndarray:
    """Commanded velocity p_r (2.9)-(2.11) for rows of 2-D sensors [m/s; world frame].

    ``q_r``, ``q_mt``: (n, 2) sensor and target positions [m]; ``p_mt``: (n, 2) target
    velocity [m/s] (its heading is theta_mt). ``target_speed`` (n,) overrides ||p_mt||
    (the dissertation's literal parameter set uses ||[3, 3]|| with heading theta_mt); by
    default it is the target's real speed. ``p_max``: the cap ||p_mt^max|| of (2.9).
    Uncapped the result equals (2.6), p_mt + lambda1 q_rt.
    """
    q_rt = q_mt - q_r
    dist = np.hypot(q_rt[:, 0], q_rt[:, 1])
    phi = np.arctan2(q_rt[:, 1], q_rt[:, 0])
    theta_mt = np.arctan2(p_mt[:, 1], p_mt[:, 0])
    speed_mt = np.hypot(p_mt[:, 0], p_mt[:, 1]) if target_speed is None else target_speed
    rad = speed_mt**2 + 2.0 * lambda1 * dist * speed_mt * np.cos(theta_mt - phi) + (lambda1 * dist) ** 2
    speed = np.sqrt(np.maximum(rad, 0.0))  # (2.8)
    if p_max is not None:
        speed = np.minimum(p_max, speed)  # (2.9)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(speed > 0, speed_mt * np.sin(theta_mt - phi) / speed, 0.0)
    rel = np.arcsin(np.clip(ratio, -1.0, 1.0))  # (2.10), principal branch
    along = speed_mt * np.cos(theta_mt - phi) + lambda1 * dist  # along-q_rt component of (2.6)
    rel = np.where(along < 0.0, np.pi - rel, rel)
    theta_r = phi + rel
    return np.stack([speed * np.cos(theta_r), speed * np.sin(theta_r)], axis=1)  # (2.11)


def potential_field_accel(
    q: np.ndarray, p: np.ndarray, q_mt: np.ndarray, p_mt: np.ndarray, known: np.ndarray,
    lambda1: float, p_max: float | None, dt_s: float, target_speed: np.ndarray | None = None,
    exact: bool = False,
) -> np.ndarray:
    """Acceleration that realises (2.11)'s velocity in one step; zero where the target is unknown.
    ``exact``: the one that moves the position by p_r dt in the step (no half-step lag)."""
    p_r = potential_field_velocity(q, q_mt, p_mt, lambda1, p_max, target_speed)
    u = (2.0 if exact else 1.0) * (p_r - p) / dt_s
    u[~known] = 0.0
    return u


class _PotentialField(LawBase):
    """The single-sensor tracker as a law of the registry (its gains are DecideConfig's)."""

    name = "potential_field"
    equation = "2.6-2.11"
    example = ("ch2_single_sensor", ("sim.steps=20",))

    def control(self, x, cfg) -> np.ndarray:
        n = x.n_out
        speed = None
        if cfg.literal_target_speed_mps is not None:
            speed = np.full(n, cfg.literal_target_speed_mps)
        return potential_field_accel(x.q[:n], x.p[:n], x.target_q, x.target_p, x.target_known, cfg.lambda1,
                                     cfg.p_max_mps, cfg.dt_s, speed, exact=cfg.velocity_command == "exact")


POTENTIAL_FIELD_LAWS = {"potential_field": _PotentialField()}

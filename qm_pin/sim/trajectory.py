"""Quintic rest-to-rest reference trajectories (the paper's Section IV, ref. [8]).

Each channel moves from ``start`` to ``end`` during ``[t0, t0 + duration]`` along

    x(t) = start + (end - start) p(s),   s = (t - t0) / duration clamped to [0, 1],
    p(s) = 10 s^3 - 15 s^4 + 6 s^5,

so position, velocity and acceleration are continuous and velocity and acceleration are
zero at both ends ("rest to rest").  The jerk is not: it jumps to 60 (end - start) /
duration^3 when the motion starts.  Units: metres for X, Y, Z (inertial frame I), radians
for psi, th1, th2; time in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..infra.errors import QmPinError

#: The six reference channels of the paper, in this order everywhere.
CHANNELS = ("x", "y", "z", "psi", "th1", "th2")
#: Highest non-zero derivative of a quintic (the 6th and higher vanish identically).
MAX_ORDER = 5

#: Coefficients of d^k p / ds^k as polynomials in s (index = power), k = 0..5.
_P_DERIVATIVES = (
    (0.0, 0.0, 0.0, 10.0, -15.0, 6.0),
    (0.0, 0.0, 30.0, -60.0, 30.0),
    (0.0, 60.0, -180.0, 120.0),
    (60.0, -360.0, 360.0),
    (-360.0, 720.0),
    (720.0,),
)


@dataclass(frozen=True)
class Quintic:
    """One rest-to-rest quintic: ``start -> end`` over ``[t0, t0 + duration]`` (s)."""

    start: float = 0.0
    end: float = 1.0
    t0: float = 0.0
    duration: float = 5.0

    def __post_init__(self) -> None:
        for name in ("start", "end", "t0", "duration"):
            if not math.isfinite(getattr(self, name)):
                raise QmPinError(f"quintic {name} must be finite, got {getattr(self, name)!r}")
        if self.duration <= 0.0:
            raise QmPinError(f"quintic duration must be > 0 s, got {self.duration!r}")
        if self.t0 < 0.0:
            raise QmPinError(f"quintic start time must be >= 0 s, got {self.t0!r}")

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def derivative(self, t: np.ndarray | float, order: int = 0,
                   side: str = "right") -> np.ndarray:
        """d^order x / dt^order at times ``t`` (s); unit of the channel per s^order.

        Derivatives of order >= 1 are zero outside the motion; at ``t0`` and ``t0 +
        duration``, where the jerk and higher derivatives jump, they take their right-hand
        limit (``side="right"``, the motion is ``[t0, t0 + duration)``) or their left-hand
        limit (``side="left"``, ``(t0, t0 + duration]``).
        """
        if order < 0:
            raise ValueError("derivative order must be >= 0")
        t = np.asarray(t, dtype=float)
        if order > MAX_ORDER:
            return np.zeros_like(t)
        T = self.duration
        s = np.clip((t - self.t0) / T, 0.0, 1.0)
        value = np.polynomial.polynomial.polyval(s, _P_DERIVATIVES[order])
        scale = (self.end - self.start) / T ** order
        if order == 0:
            return self.start + scale * value
        if side == "right":
            inside = (t >= self.t0) & (t < self.t_end)
        elif side == "left":
            inside = (t > self.t0) & (t <= self.t_end)
        else:
            raise ValueError(f"side must be 'right' or 'left', got {side!r}")
        return np.where(inside, scale * value, 0.0)


@dataclass(frozen=True)
class Reference:
    """The six quintic channels X, Y, Z, psi, th1, th2 (see :data:`CHANNELS`)."""

    x: Quintic = field(default_factory=Quintic)
    y: Quintic = field(default_factory=Quintic)
    z: Quintic = field(default_factory=Quintic)
    psi: Quintic = field(default_factory=lambda: Quintic(end=0.1))
    th1: Quintic = field(default_factory=Quintic)
    th2: Quintic = field(default_factory=Quintic)

    def channels(self) -> tuple[Quintic, ...]:
        return tuple(getattr(self, c) for c in CHANNELS)

    @property
    def t_end(self) -> float:
        """When the last channel comes to rest, s."""
        return max(c.t_end for c in self.channels())

    def jets(self, t: np.ndarray | float, side: str = "right") -> np.ndarray:
        """Derivatives 0..5 of every channel: shape ``(len(t), 6 channels, 6 orders)``
        (one-sided limits where they jump, see :meth:`Quintic.derivative`)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((t.size, len(CHANNELS), MAX_ORDER + 1))
        for j, c in enumerate(self.channels()):
            for k in range(MAX_ORDER + 1):
                out[:, j, k] = c.derivative(t, k, side)
        return out

    def jump_times(self) -> list[float]:
        """Times (s) where some channel's jerk jumps: the start and end of each motion."""
        return sorted({t for c in self.channels() for t in (c.t0, c.t_end)})

    def values(self, t: np.ndarray | float, order: int = 0) -> np.ndarray:
        """``(len(t), 6)`` array of the ``order``-th derivative of X, Y, Z, psi, th1, th2."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([c.derivative(t, order) for c in self.channels()], axis=1)


def paper_reference(duration: float = 5.0, t0: float = 0.0) -> Reference:
    """The paper's scenario (Section IV): every channel 0 -> 1 (m or rad), psi 0 -> 0.1 rad.

    The paper gives neither the duration nor the start time (its Fig. 6 is not in the
    text); ``duration`` and ``t0`` are therefore options (defaults 5 s and 0 s).
    """
    q = Quintic(0.0, 1.0, t0, duration)
    return Reference(x=q, y=q, z=q, psi=Quintic(0.0, 0.1, t0, duration), th1=q, th2=q)

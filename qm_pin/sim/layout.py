"""Named layouts of the simulator's flat vectors: loop state, per-step record, plant inputs.

One :class:`Layout` per vector, so ``closed_loop.py``, ``engines.py`` and ``api.py`` name
their parts (``STATE.part(x, "xi")``) instead of typing indices.  ``pack`` and ``unpack``
work on numpy arrays (last axis) and on CasADi column vectors.

* :data:`STATE`  ``x = [q (9), v (8), xi (6), W_m (4), v_prev (8)]`` of the closed loop;
  ``W_m`` are the rotor speeds of the motor lag (with no lag they are carried unchanged).
* :data:`RECORD` one plant step: state at its start, rotor speeds applied, joint torques,
  cos(phi) cos(theta), min W^2 demanded, max W commanded.
* :data:`PLANT`  the plant's parameters, runtime inputs of the compiled loop (the controller
  keeps its own nominal :class:`qm_pin.model.params.Params`); see
  :func:`qm_pin.sim.plant.plant_inputs`.
* :data:`GAINS`  the controller's PID gains (Table III rows), runtime inputs too:
  ``<channel>_Kp``, ``_Kd``, ``_Ki`` for z, phi, theta, psi, th1, th2.
* :data:`REF`    a reference sample (:mod:`qm_pin.sim.reference`): value, rate and
  acceleration of each coordinate, then F_mq / m.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .reference import COORDS, N_REF


class Layout:
    """Consecutive named parts of a flat vector, each of a fixed width."""

    def __init__(self, name: str, parts: tuple[tuple[str, int], ...]) -> None:
        self.name = name
        self.parts = tuple(parts)
        self.slices: dict[str, slice] = {}
        i = 0
        for part, width in self.parts:
            self.slices[part] = slice(i, i + width)
            i += width
        self.size = i

    def __repr__(self) -> str:
        return f"Layout({self.name}: {', '.join(f'{n} {w}' for n, w in self.parts)})"

    def index(self, part: str) -> int:
        """Index of a width-1 part."""
        s = self.slices[part]
        if s.stop - s.start != 1:
            raise ValueError(f"{self.name}.{part} has width {s.stop - s.start}, not 1")
        return s.start

    def part(self, x, name: str):
        """The part ``name`` of ``x`` (numpy: along the last axis; CasADi: rows)."""
        s = self.slices[name]
        if isinstance(x, (ca.SX, ca.MX, ca.DM)):
            return x[s.start:s.stop]
        return np.asarray(x)[..., s]

    def unpack(self, x) -> dict:
        """``{part: x[part]}`` of every part."""
        return {name: self.part(x, name) for name, _ in self.parts}

    def pack(self, **values):
        """The flat vector from every part by name (numpy or CasADi, widths checked)."""
        missing = [n for n, _ in self.parts if n not in values]
        extra = sorted(set(values) - set(self.slices))
        if missing or extra:
            raise ValueError(f"{self.name}.pack: missing {missing}, unknown {extra}")
        items = [values[n] for n, _ in self.parts]
        if any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in items):
            out = ca.vertcat(*items)
            if out.shape != (self.size, 1):
                raise ValueError(f"{self.name}.pack: got {out.shape}, need ({self.size}, 1)")
            return out
        arrays = [np.atleast_1d(np.asarray(v, dtype=float)) for v in items]
        for (n, w), a in zip(self.parts, arrays):
            if a.shape[-1] != w:
                raise ValueError(f"{self.name}.pack: part {n} has width {a.shape[-1]}, need {w}")
        return np.concatenate(arrays, axis=-1)


STATE = Layout("state", (("q", 9), ("v", 8), ("xi", 6), ("W_m", 4), ("v_prev", 8)))
RECORD = Layout("record", (("q", 9), ("v", 8), ("rotor_speed", 4), ("joint_torque", 2),
                           ("tilt_cos", 1), ("W2_min", 1), ("W_cmd_max", 1)))
#: Plant inputs: Params fields of the plant, then the plant options.  ``lag_on`` is 1 with
#: a motor lag (time constant ``motor_lag`` s), else 0; ``W_sat`` is the saturation speed
#: (rad/s; +inf without saturation); ``payload`` a point mass at the end effector (kg).
PLANT_PARAMS = ("m", "Ix", "Iy", "Iz", "L0", "L1", "L2", "m0", "m1", "m2",
                "rod_axial_inertia", "b", "Kd", "d", "Ir", "b1", "b2", "g")
PLANT = Layout("plant", tuple((n, 1) for n in PLANT_PARAMS)
               + (("payload", 1), ("lag_on", 1), ("motor_lag", 1), ("W_sat", 1)))
GAIN_CHANNELS = ("z", "phi", "theta", "psi", "th1", "th2")
GAINS = Layout("gains", tuple((f"{c}_{k}", 1) for c in GAIN_CHANNELS for k in ("Kp", "Kd", "Ki")))
REF = Layout("reference", tuple((f"{c}{suffix}", 1) for c in COORDS
                                for suffix in ("", "_d", "_dd")) + (("F_mq_over_m", 3),))
assert REF.size == N_REF

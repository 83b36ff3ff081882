"""The vehicle's parameter set: Table II of the paper, the single source of every number.

All values are SI: kilograms, metres, seconds, radians.  A :class:`Params` is immutable
(frozen dataclass) and validated on construction; load or save it as TOML to model another
vehicle::

    from qm_pin.model.params import Params
    p = Params.from_toml("my_vehicle.toml")   # keys are the field names below
    p.to_toml("copy.toml")

The frames and the geometry these numbers describe are fixed by ``docs/conventions.md``
(see :mod:`qm_pin.model.kinematics`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ..infra.checks import read_text
from ..infra.errors import ParameterError

#: Upper end of the sane physical range of each field (SI units): far beyond any vehicle
#: this tool models, low enough that no product of parameters overflows a double (a mass
#: of 1e300 kg ends in OverflowError deep inside the models).  Lower ends are in
#: ``Params.__post_init__`` (> 0, or >= 0 for Ir, b1, b2, g).
UPPER = {"b": 1.0, "Kd": 1.0, "d": 100.0, "Ir": 1e3, "m": 1e4, "Ix": 1e6, "Iy": 1e6,
         "Iz": 1e6, "L0": 100.0, "L1": 100.0, "L2": 100.0, "m0": 1e4, "m1": 1e4, "m2": 1e4,
         "b1": 1e6, "b2": 1e6, "g": 100.0, "rod_axial_inertia": 1e3, "W_max": 1e6}

#: Inertia about a slender rod's own axis (kg m^2).  Exactly zero makes the mass matrix
#: singular at th2 = +-pi/2 (both links on the joint-1 axis), so every model (URDF,
#: Pinocchio, the hand-derived Newton-Euler model) uses this same tiny value.
ROD_AXIAL_INERTIA = 1e-9


@dataclass(frozen=True)
class Params:
    """Physical parameters of the quadrotor manipulation system (paper, Table II).

    Attributes are in SI units; the docstring of each group gives its meaning.
    Rotor model (docs/conventions.md): thrust ``F_j = b W_j^2`` along +z_B, drag torque
    ``Kd W_j^2``, rotor inertia ``Ir`` (gyroscopic term of eqs. 45-46).
    """

    # Rotors
    b: float = 2.9842e-5  #: thrust coefficient, N s^2 (F_j = b W_j^2)
    Kd: float = 3.2320e-7  #: drag (yaw-torque) coefficient, N m s^2
    d: float = 0.25  #: distance CoM -> rotor axis, m
    Ir: float = 2.8385e-5  #: rotor inertia about its spin axis, kg m^2
    # Quadrotor body (B at its centre of mass)
    m: float = 0.486  #: quadrotor mass without the arm, kg
    Ix: float = 3.8278e-3  #: body inertia about x_B, kg m^2
    Iy: float = 3.8288e-3  #: body inertia about y_B, kg m^2
    Iz: float = 7.6566e-3  #: body inertia about z_B, kg m^2
    # Arm: link 0 (fixed rod below the body), links 1 and 2 (after joints 1 and 2)
    L0: float = 0.05  #: length of link 0 (body CoM -> joint 1), m
    L1: float = 0.1  #: length of link 1 (joint 1 -> joint 2, along x_B at home), m
    L2: float = 0.2  #: length of link 2 (joint 2 -> end effector), m
    m0: float = 0.010  #: mass of link 0, kg
    m1: float = 0.040  #: mass of link 1, kg
    m2: float = 0.070  #: mass of link 2, kg
    b1: float = 0.0  #: viscous friction of joint 1, N m s/rad
    b2: float = 0.0  #: viscous friction of joint 2, N m s/rad
    # Environment
    g: float = 9.81  #: gravity, m/s^2 (along -Z of the inertial frame)
    # Modelling choice (docs/conventions.md): inertia about each rod's own axis, kg m^2
    rod_axial_inertia: float = ROD_AXIAL_INERTIA
    #: Upper rotor speed, rad/s, used only when saturation is switched on.  Not in Table II:
    #: sqrt(3.7 N / b) ~ 352 rad/s, i.e. 3.7 N per rotor (the OCP benchmark's thrust bound).
    W_max: float = field(default=352.1)

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        positive = {"b", "Kd", "d", "m", "Ix", "Iy", "Iz", "L0", "L1", "L2", "m0", "m1", "m2",
                    "rod_axial_inertia", "W_max"}
        nonnegative = {"Ir", "b1", "b2", "g"}  # g = 0: free space (momentum tests)
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(
                    f"parameter '{f.name}' must be a number, got {value!r}")
            try:
                finite = math.isfinite(value)
            except OverflowError:  # an int beyond the double range
                finite = False
            if not finite:
                raise ParameterError(f"parameter '{f.name}' must be finite, got {value!r}")
            if f.name in positive and value <= 0.0:
                raise ParameterError(f"parameter '{f.name}' must be > 0, got {value!r}")
            if f.name in nonnegative and value < 0.0:
                raise ParameterError(f"parameter '{f.name}' must be >= 0, got {value!r}")
            if value > UPPER[f.name]:
                raise ParameterError(f"parameter '{f.name}' must be <= {UPPER[f.name]:g} "
                                     f"(sane physical range, SI units), got {value!r}")
            object.__setattr__(self, f.name, float(value))
        # Triangle inequality of the body inertia, with a relative tolerance: Table II has
        # Iz = Ix + Iy exactly, which floating point turns into Ix + Iy - Iz ~ -9e-19.
        Ix, Iy, Iz = self.Ix, self.Iy, self.Iz
        tol = 1e-9 * (Ix + Iy + Iz)
        for name, a, bb, c in (("Iz", Ix, Iy, Iz), ("Ix", Iy, Iz, Ix), ("Iy", Iz, Ix, Iy)):
            if a + bb < c - tol:
                raise ParameterError(
                    f"parameter '{name}' violates the triangle inequality of a rigid body's "
                    f"inertia ({name}={c} > sum of the other two {a + bb})")

    # ------------------------------------------------------------------ derived values
    @property
    def total_mass(self) -> float:
        """m + m0 + m1 + m2, kg (0.606 kg for Table II)."""
        return self.m + self.m0 + self.m1 + self.m2

    @property
    def body_inertia(self) -> tuple[float, float, float]:
        """Diagonal of I_f (eq. 54), kg m^2, about the body CoM in B."""
        return (self.Ix, self.Iy, self.Iz)

    def replace(self, **changes: Any) -> "Params":
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    # ------------------------------------------------------------------ TOML
    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "parameters") -> "Params":
        """Build from a mapping; missing keys keep Table II values, unknown keys are refused."""
        if not isinstance(data, dict):
            raise ParameterError(f"{source}: expected a mapping of parameter names to "
                                 f"numbers, got {type(data).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ParameterError(
                f"{source}: unknown parameter(s) {', '.join(unknown)} "
                f"(known: {', '.join(sorted(names))})")
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Params":
        """Load a TOML file of ``name = value`` lines (a ``[params]`` table is also accepted)."""
        path = Path(path)
        text = read_text(path, "parameter file", ParameterError)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{path}: not valid TOML ({exc})") from None
        if set(data) == {"params"} and isinstance(data["params"], dict):
            data = data["params"]
        return cls.from_dict(data, source=str(path))

    def to_toml(self, path: str | Path | None = None) -> str:
        """TOML text of this parameter set (written to ``path`` if given)."""
        lines = ["# qm-pin vehicle parameters (SI units); see qm_pin/model/params.py for meanings"]
        lines += [f"{k} = {v!r}" for k, v in self.as_dict().items()]
        text = "\n".join(lines) + "\n"
        if path is not None:
            from ..infra.atomic import write_text

            write_text(path, text)
        return text


#: Largest magnitude of a controller gain (Table III's largest is 115).
MAX_GAIN = 1e6


@dataclass(frozen=True)
class PID:
    """Gains of one PID channel: U = x_dd_d + Kp e + Kd e_dot + Ki int(e) (eqs. 60-71)."""

    Kp: float
    Kd: float
    Ki: float

    def __post_init__(self) -> None:
        for name in ("Kp", "Kd", "Ki"):  # any sign (a test destabilises on purpose)
            value = getattr(self, name)
            if type(value).__module__.startswith("casadi"):
                continue  # a symbolic gain: the compiled loop takes the gains as an input
            try:
                ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                      and abs(float(value)) <= MAX_GAIN)
            except (TypeError, ValueError, OverflowError):
                ok = False
            if not ok:
                raise ParameterError(f"gain '{name}' must be a finite number of magnitude "
                                     f"<= {MAX_GAIN:g}, got {value!r}")
            object.__setattr__(self, name, float(value))


@dataclass(frozen=True)
class Gains:
    """Controller gains, Table III of the paper (each channel [Kp, Kd, Ki])."""

    z: PID = PID(16.0, 1.0, 8.0)
    phi: PID = PID(64.0, 16.0, 1.0)
    theta: PID = PID(115.0, 0.01, 0.01)
    psi: PID = PID(64.0, 6.0, 2.0)
    th1: PID = PID(64.0, 16.0, 1.0)
    th2: PID = PID(64.0, 16.0, 1.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            if not isinstance(getattr(self, f.name), PID):
                raise ParameterError(f"gains '{f.name}' must be a PID(Kp, Kd, Ki), got "
                                     f"{getattr(self, f.name)!r}")


#: Table II, as printed (with the ambiguities settled by docs/conventions.md).
TABLE_II = Params()
#: Table III, as printed.
TABLE_III = Gains()

"""Thruster layouts of multirotors: where each rotor pushes, and the wrench it makes on the base.

Thruster j sits at ``r_j`` in the base frame B (the URDF's root link frame, which is Pinocchio's
free-flyer frame), pushes with thrust ``f_j = c_f W_j^2`` (N, W_j its speed in rad/s) along the
unit axis ``a_j`` (in B), and spins with direction ``s_j`` (+1: counter-clockwise about
``a_j``, right-handed; -1: clockwise).  Its drag moment on the body opposes the spin:
``-s_j c_m W_j^2 a_j = -s_j (c_m / c_f) f_j a_j``.  The body wrench about the origin of B, in B:

    F_B = sum_j f_j a_j
    M_B = sum_j f_j (r_j x a_j - s_j (c_m / c_f) a_j)

that is ``[F_B; M_B] = A f`` with the 6 x n allocation matrix :func:`allocation_matrix`.  For a
free-flyer root the generalised force of the base is exactly ``[F_B; M_B]`` (Pinocchio's base
velocity is expressed in B), so ``tau = [A f; tau_joints]``.  The rotors' gyroscopic moment is
neglected (as in :func:`qm_pin.model.dynamics.exact_functions`'s ``fd_u``).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .params import Params

#: The paper's "+" layout (docs/conventions.md, eqs. 48-52), the one home of this fact: rotor
#: j's position in B in units of d, and the sign of its drag moment about +z_B (eq. 52).
ROTOR_POSITIONS_D = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
YAW_SIGNS = (-1.0, 1.0, -1.0, 1.0)


@dataclass(frozen=True)
class Thruster:
    """One rotor: position r_B (m), unit axis a_B, spin +-1, c_f (N s^2), c_m (N m s^2),
    thrust bounds (N)."""

    position_B: tuple[float, float, float]
    axis_B: tuple[float, float, float]
    spin: int
    c_f: float
    c_m: float
    f_min: float
    f_max: float

    def __post_init__(self) -> None:
        """Types and ranges (qm_pin.infra.checks: InputError, a ValueError, naming the field)."""
        from ..infra import checks as C
        from ..infra.errors import InputError

        spin = self.spin
        if isinstance(spin, (bool, np.bool_)) or not isinstance(spin, numbers.Integral) \
                or spin not in (-1, 1):
            raise InputError(f"spin must be +1 (counter-clockwise about the axis) or -1 "
                             f"(clockwise), got {spin!r}")
        for name in ("position_B", "axis_B"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) \
                    or len(value) != 3:
                raise InputError(f"{name} must be 3 numbers, got {value!r}")
            object.__setattr__(self, name, tuple(
                C.number(f"{name}[{i}]", x, unit="m" if name == "position_B" else "")
                for i, x in enumerate(value)))
        if not abs(np.linalg.norm(self.axis_B) - 1.0) < 1e-9:
            raise InputError(f"axis_B must be a unit vector, got {self.axis_B}")
        object.__setattr__(self, "spin", int(spin))
        for name, lo, lo_open, unit in (("c_f", 0.0, True, "N s^2"), ("c_m", 0.0, False, "N m s^2"),
                                        ("f_min", None, False, "N")):
            object.__setattr__(self, name, C.number(name, getattr(self, name), lo,
                                                    lo_open=lo_open, unit=unit))
        object.__setattr__(self, "f_max", C.number("f_max", self.f_max, self.f_min,
                                                   unit="N (at least f_min)"))


@dataclass(frozen=True)
class ThrusterLayout:
    """Rotors of one vehicle, all on its base (root) body."""

    name: str
    thrusters: tuple[Thruster, ...]

    @property
    def n(self) -> int:
        return len(self.thrusters)

    @property
    def f_min(self) -> np.ndarray:
        return np.array([t.f_min for t in self.thrusters])

    @property
    def f_max(self) -> np.ndarray:
        return np.array([t.f_max for t in self.thrusters])


def allocation_matrix(layout: ThrusterLayout) -> np.ndarray:
    """A (6 x n): body wrench [F_B (N); M_B (N m)] about B's origin, in B, = A f."""
    cols = []
    for t in layout.thrusters:
        r, a = np.asarray(t.position_B, float), np.asarray(t.axis_B, float)
        cols.append(np.concatenate([a, np.cross(r, a) - t.spin * (t.c_m / t.c_f) * a]))
    return np.column_stack(cols)


def rotor_speeds(layout: ThrusterLayout, f: np.ndarray) -> np.ndarray:
    """W_j = sqrt(f_j / c_f) (rad/s) of thrusts f (N, ..., n); negative thrusts clip to 0."""
    c_f = np.array([t.c_f for t in layout.thrusters])
    return np.sqrt(np.clip(np.asarray(f, float), 0.0, None) / c_f)


@lru_cache(maxsize=16)
def paper_layout(p: Params) -> ThrusterLayout:
    """The paper's "+" quadrotor (docs/conventions.md; eqs. 48-52): rotor j at
    d ROTOR_POSITIONS_D[j].

    Its yaw sign in eq. 52 is the sign of its drag moment along +z_B, i.e. ``-spin``;
    thrust bounds [0, b W_max^2].
    """
    thrusters = tuple(
        Thruster(tuple(p.d * c for c in pos), (0.0, 0.0, 1.0), int(-yaw), p.b, p.Kd,
                 0.0, p.b * p.W_max ** 2)
        for pos, yaw in zip(ROTOR_POSITIONS_D, YAW_SIGNS, strict=True))
    return ThrusterLayout("paper quadrotor", thrusters)


#: Borinot's hexarotor, from its upstream description PepMS/hidro_robots
#: (robots/borinot/xacro/definition.urdf.xacro: rotor positions and cw/ccw directions;
#: robots/common/xacro/multicopter.xacro: Gazebo motor model motorConstant 3.847e-6 N s^2,
#: momentConstant 0.016894178436859097 m, maxRotVelocity 2236 rad/s).  The example-robot-data
#: URDF has no rotor links, so these numbers are not in it.
BORINOT_ROTORS = (  # (x, y, z) in borinot__base_link (m), direction
    ((0.0, -0.185, 0.05), "cw"),
    ((0.0, 0.185, 0.05), "ccw"),
    ((0.1602146997, 0.0925, 0.05), "cw"),
    ((-0.1602146997, -0.0925, 0.05), "ccw"),
    ((0.1602146997, -0.0925, 0.05), "ccw"),
    ((-0.1602146997, 0.0925, 0.05), "cw"),
)
BORINOT_C_F = 3.847e-6
BORINOT_MOMENT_CONSTANT = 0.016894178436859097
BORINOT_W_MAX = 2236.0


def borinot_layout() -> ThrusterLayout:
    """Borinot's six rotors (see :data:`BORINOT_ROTORS`), thrust in [0, c_f W_max^2]."""
    c_m = BORINOT_C_F * BORINOT_MOMENT_CONSTANT
    thrusters = tuple(
        Thruster(pos, (0.0, 0.0, 1.0), 1 if direction == "ccw" else -1, BORINOT_C_F, c_m,
                 0.0, BORINOT_C_F * BORINOT_W_MAX ** 2)
        for pos, direction in BORINOT_ROTORS)
    return ThrusterLayout("Borinot hexarotor", thrusters)


_THRUSTER_KEYS = {"position", "axis", "spin", "c_f", "c_m", "f_min", "f_max"}


def layout_from_toml(path) -> ThrusterLayout:
    """A thruster layout from a TOML file (SI units, vectors in the base frame B)::

        name = "my hexarotor"
        [[thruster]]
        position = [0.2, 0.0, 0.05]   # m
        axis = [0.0, 0.0, 1.0]        # unit vector
        spin = 1                      # +1 counter-clockwise about axis, -1 clockwise
        c_f = 3.8e-6                  # N s^2   (f = c_f W^2)
        c_m = 6.5e-8                  # N m s^2 (drag moment c_m W^2)
        f_min = 0.0                   # N
        f_max = 19.0                  # N

    Raises :class:`qm_pin.infra.errors.ParameterError` naming the thruster and field at fault.
    """
    import tomllib
    from pathlib import Path

    from ..infra.checks import read_text
    from ..infra.errors import ParameterError

    path = Path(path)
    try:
        data = tomllib.loads(read_text(path, "thruster file", ParameterError))
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML ({exc})") from None
    rows = data.get("thruster")
    if not isinstance(rows, list) or not rows:
        raise ParameterError(f"{path}: no [[thruster]] tables")
    thrusters = []
    for j, row in enumerate(rows, start=1):
        if not isinstance(row, dict):
            raise ParameterError(f"{path}: thruster {j} is not a [[thruster]] table")
        missing, unknown = _THRUSTER_KEYS - set(row), set(row) - _THRUSTER_KEYS
        if missing or unknown:
            raise ParameterError(f"{path}: thruster {j}: missing {sorted(missing)} / "
                                 f"unknown {sorted(unknown)} keys")
        for key in ("position", "axis"):  # the file's names for position_B, axis_B
            v = row[key]
            if not (isinstance(v, list) and len(v) == 3 and all(
                    isinstance(x, numbers.Real) and not isinstance(x, bool)
                    and np.isfinite(x) for x in v)):
                raise ParameterError(f"{path}: thruster {j}: position and axis must be 3 "
                                     f"finite numbers, got {key} = {v!r}")
        try:  # the values as written: no conversion (1.5 is not a spin, "3" not a length)
            thrusters.append(Thruster(row["position"], row["axis"], row["spin"], row["c_f"],
                                      row["c_m"], row["f_min"], row["f_max"]))
        except (TypeError, ValueError) as exc:  # InputError(TypeError) of qm_pin.infra.checks
            raise ParameterError(f"{path}: thruster {j}: {exc}") from None
    return ThrusterLayout(str(data.get("name", path.stem)), tuple(thrusters))


def _num(x: float) -> str:
    return repr(float(x))


def layout_to_toml(layout: ThrusterLayout, header: str = "") -> str:
    """TOML text of a layout that :func:`layout_from_toml` reads back to the same layout.

    ``header`` lines are written first as comments.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines.append(f'name = "{layout.name}"')
    for t in layout.thrusters:
        lines += ["", "[[thruster]]",
                  f"position = [{', '.join(_num(c) for c in t.position_B)}]",
                  f"axis = [{', '.join(_num(c) for c in t.axis_B)}]",
                  f"spin = {t.spin}", f"c_f = {_num(t.c_f)}", f"c_m = {_num(t.c_m)}",
                  f"f_min = {_num(t.f_min)}", f"f_max = {_num(t.f_max)}"]
    return "\n".join(lines) + "\n"


#: Header of examples/paper_thrusters.toml (``python -m qm_pin.model.thrusters > FILE`` writes it).
PAPER_TOML_HEADER = ("The paper's \"+\" quadrotor (docs/conventions.md) as a thruster layout for "
                     "qm-pin optimize --urdf.\nGenerated from Table II by qm_pin.model.thrusters."
                     "paper_layout (python -m qm_pin.model.thrusters); f_max = b W_max^2.")


def paper_toml(p: Params | None = None) -> str:
    """The text of examples/paper_thrusters.toml: :func:`paper_layout` of Table II."""
    from .params import TABLE_II

    return layout_to_toml(paper_layout(TABLE_II if p is None else p), PAPER_TOML_HEADER)


if __name__ == "__main__":
    print(paper_toml(), end="")

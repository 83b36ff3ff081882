"""Study definitions: what varies, how, and how each row's values and seed are derived.

A study is a kind (``robustness``, ``reach-map``, ``gains``), a base scenario and a set of
*factors*, each a distribution (``normal``, ``uniform``, ``fixed``) or a grid (``grid``
evenly spaced, ``values`` listed).  Grids multiply (row order: C order over the grid
factors in the order given, the last fastest); sampled factors are drawn per row.

Row ``i`` of a study with seed ``S`` uses the generator
``numpy.random.default_rng(SeedSequence(S, spawn_key=(i,)))`` and draws the sampled factors
in the order given, so a row's values depend on (S, i) alone: the table is the same
whatever the number of workers or the order in which chunks finish.

Factor names and units (``docs/conventions.md`` for the parameters' meaning):

* robustness: relative errors of the plant's parameters ``m Ix Iy Iz L0 L1 L2 m0 m1 m2 b
  Kd Ir`` (plant value = Table II value x (1 + e), e > -1), ``I_body`` (Ix, Iy, Iz
  together); ``payload`` (kg, >= 0, an
  end-effector mass unknown to the controller); ``motor_lag`` (s, > 0).  All of them are
  the PLANT's: the controller keeps the scenario's nominal model (Table II).
* robustness, initial-state error (vector factors: each component drawn in turn from the
  distribution, one column ``NAME.COMPONENT`` each; ``normal``, ``uniform`` or ``fixed``,
  which sets every component to its value):
  ``x0_position`` (m, frame I: .x .y .z), ``x0_velocity`` (m/s, frame I: .x .y .z),
  ``x0_attitude`` (rad, rotation vector in frame B applied to the initial attitude: .x .y .z),
  ``x0_arm`` (rad: .th1 .th2), added to the scenario's initial state.
* gains: Table III gains ``CHANNEL.K`` with CHANNEL in z phi theta psi th1 th2 and K in
  Kp Kd Ki (absolute, >= 0).
* reach-map: end-effector target ``x y z`` (m, frame I).

A definition is written on the command line (``--vary NAME=normal(MEAN,STD)``, see
:func:`parse_factor`) or in a TOML study file (:func:`load_study_file`).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..infra.errors import QmPinError

#: The kinds of study (``qm-pin study KIND``).
KINDS = ("robustness", "reach-map", "gains")
PARAM_FACTORS = ("m", "Ix", "Iy", "Iz", "L0", "L1", "L2", "m0", "m1", "m2", "b", "Kd", "Ir")
#: Relative error of the three body inertias together (Table II's body is flat, Iz = Ix + Iy:
#: perturbing one alone breaks the triangle inequality half of the time).
INERTIA_FACTOR = "I_body"
PLANT_FACTORS = ("payload", "motor_lag")
#: Initial-state error factors (vector factors): their components, one column each.
STATE_FACTORS = {"x0_position": ("x", "y", "z"), "x0_velocity": ("x", "y", "z"),
                 "x0_attitude": ("x", "y", "z"), "x0_arm": ("th1", "th2")}
GAIN_CHANNELS = ("z", "phi", "theta", "psi", "th1", "th2")
GAIN_FACTORS = tuple(f"{c}.{k}" for c in GAIN_CHANNELS for k in ("Kp", "Kd", "Ki"))
TARGET_FACTORS = ("x", "y", "z")
FACTORS = {"robustness": PARAM_FACTORS + (INERTIA_FACTOR,) + PLANT_FACTORS
           + tuple(STATE_FACTORS), "gains": GAIN_FACTORS, "reach-map": TARGET_FACTORS}
DISTRIBUTIONS = ("normal", "uniform", "fixed")
GRIDS = ("grid", "values")
#: Grid sizes above this are refused (a typo in a grid would otherwise queue millions).
MAX_ROWS = 10_000_000


class StudyError(QmPinError, ValueError):
    """A study definition is malformed: the message names the factor or field."""


@dataclass(frozen=True)
class Factor:
    """One varied quantity: ``kind`` in DISTRIBUTIONS + GRIDS, its numbers ``args``."""

    name: str
    kind: str
    args: tuple[float, ...]

    @property
    def is_grid(self) -> bool:
        return self.kind in GRIDS

    @property
    def columns(self) -> tuple[str, ...]:
        """The table's columns of this factor: its name, or ``NAME.COMPONENT`` for a vector
        factor (STATE_FACTORS)."""
        if self.name in STATE_FACTORS:
            return tuple(f"{self.name}.{c}" for c in STATE_FACTORS[self.name])
        return (self.name,)

    def grid(self) -> np.ndarray:
        if self.kind == "grid":
            lo, hi, n = self.args
            return np.linspace(lo, hi, int(n))
        return np.asarray(self.args, dtype=float)

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "normal":
            return float(rng.normal(self.args[0], self.args[1]))
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        return float(self.args[0])

    def text(self) -> str:
        return f"{self.name}={self.kind}({','.join(f'{a:g}' for a in self.args)})"


@dataclass(frozen=True)
class StudyDefinition:
    """Everything that fixes a study's table (hashed into its id)."""

    kind: str
    factors: tuple[Factor, ...] = ()
    runs: int = 1
    seed: int = 0
    scenario: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate(self)

    # ------------------------------------------------------------------ rows
    @property
    def grid_factors(self) -> tuple[Factor, ...]:
        return tuple(f for f in self.factors if f.is_grid)

    @property
    def sampled_factors(self) -> tuple[Factor, ...]:
        return tuple(f for f in self.factors if not f.is_grid)

    @property
    def grid_size(self) -> int:
        return int(np.prod([len(f.grid()) for f in self.grid_factors])) if self.grid_factors \
            else 1

    @property
    def n_rows(self) -> int:
        """Grid points x runs (runs: samples per grid point)."""
        return self.grid_size * self.runs

    def row_seed(self, index: int) -> int:
        """The row's seed: a 63-bit integer of SeedSequence(seed, spawn_key=(index,))."""
        ss = np.random.SeedSequence(self.seed, spawn_key=(index,))
        return int(ss.generate_state(2, np.uint64)[0] >> np.uint64(1))

    def row_values(self, index: int) -> dict[str, float]:
        """Factor values of row ``index`` (grid point index // runs, draws by its seed)."""
        out: dict[str, float] = {}
        g = index // self.runs
        sizes = [len(f.grid()) for f in self.grid_factors]
        for f, k in zip(self.grid_factors, np.unravel_index(g, sizes) if sizes else ()):
            out[f.name] = float(f.grid()[k])
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(index,)))
        for f in self.sampled_factors:
            for col in f.columns:  # a vector factor: its components drawn in turn
                out[col] = f.draw(rng)
        return out

    def rows(self, indices) -> list[dict]:
        """Row descriptions {"row", "seed", "values"} for the given row indices."""
        return [{"row": int(i), "seed": self.row_seed(int(i)), "values": self.row_values(int(i))}
                for i in indices]

    # ------------------------------------------------------------------ identity
    def as_dict(self) -> dict:
        d = asdict(self)
        d["factors"] = [{"name": f.name, "kind": f.kind, "args": list(f.args)}
                        for f in self.factors]
        return d

    @property
    def study_id(self) -> str:
        text = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:12]


# ----------------------------------------------------------------------------- checks
def _check_factor(kind: str, f: Factor) -> None:
    allowed = FACTORS[kind]
    if f.name not in allowed:
        raise StudyError(f"unknown parameter '{f.name}' for a {kind} study "
                         f"(known: {', '.join(allowed)})")
    a = f.args
    if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in a):
        raise StudyError(f"factor '{f.name}': numbers must be finite, got {a}")
    n_args = {"normal": 2, "uniform": 2, "fixed": 1, "grid": 3}
    if f.kind not in n_args and f.kind != "values":
        raise StudyError(f"factor '{f.name}': unknown distribution '{f.kind}' "
                         f"(choose {', '.join(DISTRIBUTIONS + GRIDS)})")
    if f.kind in n_args and len(a) != n_args[f.kind]:
        raise StudyError(f"factor '{f.name}': {f.kind} takes {n_args[f.kind]} numbers, "
                         f"got {len(a)}")
    if f.kind == "normal" and a[1] < 0:
        raise StudyError(f"factor '{f.name}': standard deviation must be >= 0, got {a[1]:g}")
    if f.kind == "uniform" and not a[0] <= a[1]:
        raise StudyError(f"factor '{f.name}': uniform(LO,HI) needs LO <= HI, got {a}")
    if f.kind == "grid" and not (float(a[2]).is_integer() and a[2] >= 1 and a[0] <= a[1]):
        raise StudyError(f"factor '{f.name}': grid(LO,HI,N) needs LO <= HI and an integer "
                         f"N >= 1, got {a}")
    if f.kind == "values" and not a:
        raise StudyError(f"factor '{f.name}': empty grid (values() lists no value)")
    if f.name in STATE_FACTORS and f.is_grid:
        raise StudyError(f"factor '{f.name}' is a vector ({', '.join(f.columns)}) drawn one "
                         f"component at a time: use normal, uniform or fixed, not {f.kind}")
    # ranges of the values themselves, where a distribution cannot leave them
    lo, hi = _support(f)
    limits = {"payload": (0.0, "kg, >= 0"), "motor_lag": (1e-6, "s, > 0")}
    if f.name in limits and lo < limits[f.name][0]:
        raise StudyError(f"factor '{f.name}' can take {lo:g} ({limits[f.name][1]}); "
                         "use uniform or values within range")
    if f.name in PARAM_FACTORS + (INERTIA_FACTOR,) and lo <= -1.0:
        raise StudyError(f"factor '{f.name}' is a relative error and must stay > -1 "
                         f"(got a value {lo:g})")
    if f.name in GAIN_FACTORS and lo < 0.0:
        raise StudyError(f"factor '{f.name}': gains must be >= 0, got {lo:g}")


def _support(f: Factor) -> tuple[float, float]:
    """Smallest and largest value the factor is meant to take (normal: its mean; a draw
    out of range, e.g. a negative mass, becomes a row with status ``error``)."""
    if f.kind == "normal":
        return f.args[0], f.args[0]
    if f.kind in ("uniform",):
        return f.args[0], f.args[1]
    if f.kind == "grid":
        return f.args[0], f.args[1]
    return min(f.args), max(f.args)


def validate(d: StudyDefinition) -> None:
    if d.kind not in KINDS:
        raise StudyError(f"unknown study kind '{d.kind}' (choose {', '.join(KINDS)})")
    if not (isinstance(d.runs, int) and d.runs >= 1):
        raise StudyError(f"runs must be an integer >= 1, got {d.runs!r}")
    if not (isinstance(d.seed, int) and d.seed >= 0):
        raise StudyError(f"seed must be an integer >= 0, got {d.seed!r}")
    names = [f.name for f in d.factors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise StudyError(f"factor(s) given twice: {', '.join(dup)}")
    for f in d.factors:
        _check_factor(d.kind, f)
    if d.kind == "reach-map" and d.sampled_factors and d.runs < 1:
        raise StudyError("reach-map: runs must be >= 1")
    if d.n_rows > MAX_ROWS:
        raise StudyError(f"the study has {d.n_rows} rows (more than {MAX_ROWS})")


# ----------------------------------------------------------------------------- parsing
_FACTOR = re.compile(r"^\s*([A-Za-z0-9_.]+)\s*=\s*([a-z]+)\s*\((.*)\)\s*$")


def parse_factor(text: str) -> Factor:
    """``NAME=KIND(a,b,...)``, e.g. ``m=normal(0,0.05)``, ``x=grid(-1,1,20)``,
    ``payload=uniform(0,0.02)``, ``phi.Kd=values(4,8,16)``."""
    m = _FACTOR.match(text)
    if not m:
        raise StudyError(f"cannot read factor '{text}' (write NAME=KIND(a,b,...), e.g. "
                         "m=normal(0,0.05) or x=grid(-1,1,20))")
    name, kind, body = m.groups()
    try:
        args = tuple(float(s) for s in body.split(",") if s.strip())
    except ValueError:
        raise StudyError(f"factor '{name}': arguments must be numbers, got '{body}'") from None
    return Factor(name, kind, args)


def factor_from_toml(name: str, spec) -> Factor:
    """A TOML factor: ``m = {normal = [0, 0.05]}`` or the string form ``"normal(0, 0.05)"``."""
    if isinstance(spec, str):
        return parse_factor(f"{name}={spec}")
    if isinstance(spec, dict) and len(spec) == 1:
        (kind, args), = spec.items()
        args = args if isinstance(args, list) else [args]
        if not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args):
            raise StudyError(f"factor '{name}': arguments must be numbers, got {args}")
        return Factor(name, kind, tuple(float(a) for a in args))
    raise StudyError(f"factor '{name}': write {{normal = [MEAN, STD]}} or "
                     f"\"normal(MEAN, STD)\", got {spec!r}")


STUDY_FILE_KEYS = ("kind", "runs", "seed", "scenario", "factors")


def load_study_file(path: str | Path) -> dict:
    """Read a TOML study file: ``kind``, ``runs``, ``seed``, ``[scenario]`` (SimConfig or
    problem options), ``[factors]`` (see :func:`factor_from_toml`).  Returns the fields
    of a :class:`StudyDefinition` found in it."""
    from ..infra.checks import read_text

    path = Path(path)
    try:
        data = tomllib.loads(read_text(path, "study file", StudyError))
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - set(STUDY_FILE_KEYS))
    if unknown:
        raise StudyError(f"{path}: unknown key(s) {', '.join(unknown)} "
                         f"(known: {', '.join(STUDY_FILE_KEYS)})")
    out = {k: data[k] for k in ("kind", "runs", "seed") if k in data}
    for table in ("scenario", "factors"):
        if table in data and not isinstance(data[table], dict):
            raise StudyError(f"{path}: [{table}] must be a table of name = value lines, got "
                             f"{type(data[table]).__name__} {data[table]!r}")
    if "scenario" in data:
        out["scenario"] = dict(data["scenario"])
    if "factors" in data:
        out["factors"] = tuple(factor_from_toml(n, s) for n, s in data["factors"].items())
    return out


def default_factors(kind: str, scenario: dict | None = None) -> tuple[Factor, ...]:
    """The factors of a study given none.

    robustness: 5 uncertain parameters (m, the body inertias, m2, b, Kd: relative std 5 %,
    b 3 %) and a payload up to 20 g; gains: theta's Kp x Kd grid around Table III's;
    reach-map: a 20 x 20 x 10 grid of targets in the problem's reach."""
    scenario = scenario or {}
    if kind == "robustness":
        return tuple(parse_factor(t) for t in (
            "m=normal(0,0.05)", "I_body=normal(0,0.05)", "m2=normal(0,0.05)", "b=normal(0,0.03)",
            "Kd=normal(0,0.05)", "payload=uniform(0,0.02)"))
    if kind == "gains":
        return (parse_factor("theta.Kp=grid(20,200,8)"), parse_factor("theta.Kd=grid(0,16,8)"))
    if kind == "reach-map":
        if scenario.get("problem") == "demining":  # ground at z = -1, body 1 m above it
            z = "z=grid(-1.0,-0.55,10)"
            return (parse_factor("x=grid(-0.8,0.8,20)"), parse_factor("y=grid(-0.8,0.8,20)"),
                    parse_factor(z))
        return (parse_factor("x=grid(-1,1,20)"), parse_factor("y=grid(-1,1,20)"),
                parse_factor("z=grid(-0.5,0.5,10)"))
    raise StudyError(f"unknown study kind '{kind}' (choose {', '.join(KINDS)})")

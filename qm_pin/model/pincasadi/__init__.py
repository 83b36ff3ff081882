"""Pinocchio's own algorithms as CasADi Functions, for any URDF, from pip wheels alone.

The PyPI wheel of pin ships no ``pinocchio.casadi``.  This package compiles (once, cached: see
:mod:`qm_pin.model.pincasadi.build`) a small C++ program that casts the ``ModelTpl<double>`` parsed
from a URDF to ``ModelTpl<casadi::SX>``, runs Pinocchio's templates on SX symbols and saves
``casadi.Function`` files; the Functions of a URDF are cached by the URDF's SHA-256.  Each
cached folder has a ``manifest.json`` with the size and SHA-256 of every file and the versions
it was made with; a folder that does not match it (a truncated, altered or missing file, other
versions) is regenerated before anything in it is deserialised (see ``docs/reliability.md``).

>>> from qm_pin.model.pincasadi import pinocchio_functions
>>> f = pinocchio_functions("robot.urdf", frames=("ee",))    # doctest: +SKIP
>>> a = f.aba(q, v, tau)                                      # doctest: +SKIP

Coordinates are Pinocchio's: with the default free-flyer root,
``q = [p_W (3), quat_WB (x y z w), joints]`` and ``v = [v_B, w_B, joint rates]`` (base
velocity in the base frame B), SI units.  Functions (all ``casadi.Function`` on SX graphs):

* ``aba(q, v, tau) -> a``: forward dynamics, a = M(q)^-1 (tau - b(q, v)) (Featherstone's ABA)
* ``rnea(q, v, a) -> tau``: inverse dynamics, tau = M(q) a + b(q, v)
* ``crba(q) -> M``: joint-space inertia matrix, nv x nv, symmetric
* ``nle(q, v) -> b``: Coriolis, centrifugal and gravity terms
* ``integrate(q, v) -> q_next`` (q (+) v) and ``difference(q0, q1) -> v`` (q1 (-) q0)
* ``frames[name](q) -> (p_W, R_WF, J_W, J_F)``: placement of the frame in the world and its
  6 x nv Jacobian [linear; angular] in the LOCAL_WORLD_ALIGNED (J_W) and LOCAL (J_F) frames.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from ...infra import cache
from ...infra.checks import read_text
from ...infra.errors import ModelError
from ...infra.interrupt import run_child
from ..params import TABLE_II, Params
from .build import PinCasadiBuildError, PinCasadiUnavailable, generator, toolchain

__all__ = ["PinFunctions", "pinocchio_functions", "paper_vehicle_functions", "ROOTS",
           "PinCasadiUnavailable", "PinCasadiBuildError", "toolchain"]

#: Root joints the generator offers: a free-flyer (SE(3)) base, or the URDF fixed to the world.
ROOTS = ("free-flyer", "fixed")
_DYNAMICS = ("aba", "rnea", "crba", "nle", "integrate", "difference")


@dataclass(frozen=True)
class PinFunctions:
    """CasADi Functions of one URDF (see the module docstring) and its Pinocchio model."""

    model: pin.Model
    root: str
    urdf_sha256: str
    aba: ca.Function
    rnea: ca.Function
    crba: ca.Function
    nle: ca.Function
    integrate: ca.Function
    difference: ca.Function
    frames: dict[str, ca.Function] = field(default_factory=dict)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    def frame_position(self, name: str, q) -> object:
        """Position p_W (3) of frame ``name`` in the world at ``q`` (m)."""
        if name not in self.frames:
            raise ModelError(f"frame '{name}' was not generated (pass it in frames=...)")
        return self.frames[name](q)[0]


def read_urdf(urdf: str | Path) -> str:
    """URDF text of a path, or ``urdf`` itself when it is already XML text."""
    if isinstance(urdf, str) and urdf.lstrip().startswith("<"):
        return urdf
    if not isinstance(urdf, (str, Path)):
        raise ModelError(f"urdf must be a path or URDF text, got {type(urdf).__name__}")
    return read_text(Path(urdf), "URDF", ModelError)


def parse_model(xml: str, root: str = "free-flyer") -> pin.Model:
    """Pinocchio model (double) of a URDF text; ModelError if it is not a usable URDF."""
    if root not in ROOTS:
        raise ModelError(f"unknown root joint '{root}' (choose one of {', '.join(ROOTS)})")
    try:
        if root == "free-flyer":
            return pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
        return pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "parse error"
        raise ModelError(f"not a usable URDF ({first})") from None


#: Gravity of the models the generator builds (Pinocchio's default, ``Model::gravity981``).
GENERATOR_GRAVITY = 9.81


def with_gravity(fun: dict[str, ca.Function], nq: int, nv: int,
                 g: float) -> dict[str, ca.Function]:
    """The dynamics Functions for gravity ``(0, 0, -g)`` from those made at 9.81 m/s^2.

    The generalised gravity is linear in g, ``G_g(q) = (g / 9.81) G(q)`` with
    ``G(q) = rnea(q, 0, 0)``, for any root joint; so ``rnea_g = rnea + (s - 1) G``,
    ``nle_g = nle + (s - 1) G`` and ``aba_g(q, v, tau) = aba(q, v, tau - (s - 1) G)``,
    ``s = g / 9.81``.  The mass matrix and the configuration maps do not depend on g.
    """
    if g == GENERATOR_GRAVITY:
        return fun
    k = g / GENERATOR_GRAVITY - 1.0
    q, v, a = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("a", nv)
    G = fun["rnea"](q, ca.SX.zeros(nv), ca.SX.zeros(nv))
    out = dict(fun)
    out["rnea"] = ca.Function("rnea", [q, v, a], [fun["rnea"](q, v, a) + k * G],
                              ["q", "v", "a"], ["tau"])
    out["nle"] = ca.Function("nle", [q, v], [fun["nle"](q, v) + k * G], ["q", "v"], ["b"])
    out["aba"] = ca.Function("aba", [q, v, a], [fun["aba"](q, v, a - k * G)],
                             ["q", "v", "tau"], ["a"])
    return out


def pinocchio_functions(urdf: str | Path, root: str = "free-flyer",
                        frames: tuple[str, ...] | list[str] = (),
                        gravity: float = GENERATOR_GRAVITY) -> PinFunctions:
    """Pinocchio's ABA, RNEA, CRBA, NLE, integrate, difference and frame kinematics of ``urdf``.

    ``urdf`` is a path or the URDF text.  Builds the generator on first use (minutes, once per
    environment), then generates the Functions of this URDF once (cached by content hash).
    ``gravity`` is g (m/s^2) along -Z of the world.
    Raises :class:`PinCasadiUnavailable` (what is missing) when no compiler or header is found,
    :class:`~qm_pin.infra.errors.ModelError` for a bad URDF or an unknown frame.
    """
    xml = read_urdf(urdf)
    model = parse_model(xml, root)
    frames = tuple(frames)
    for name in frames:
        if not model.existFrame(name):
            raise ModelError(f"the URDF has no frame named '{name}'")
    exe = generator()
    sha = hashlib.sha256(xml.encode()).hexdigest()
    names = [*_DYNAMICS, *(f"frame_{i}" for i in range(len(frames)))]
    why = ""
    for attempt in range(2):
        folder = _generated(exe, xml, sha, root, frames, force=attempt > 0)
        try:
            loaded = {n: ca.Function.load(str(folder / f"{n}.casadi")) for n in names}
        except RuntimeError as exc:  # matched its manifest yet does not deserialise
            why = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else "load failed"
            continue
        fun = with_gravity({n: loaded[n] for n in _DYNAMICS}, model.nq, model.nv,
                           float(gravity))
        model.gravity = pin.Motion(np.array([0.0, 0.0, -float(gravity)]), np.zeros(3))
        frame_funs = {n: loaded[f"frame_{i}"] for i, n in enumerate(frames)}
        return PinFunctions(model=model, root=root, urdf_sha256=sha, frames=frame_funs, **fun)
    raise PinCasadiBuildError(f"the generated Functions in {folder} do not load: {why}")


def functions_versions(exe: Path) -> dict[str, str]:
    return cache.version_stamp(generator=exe.parent.name)


def folder_problem(folder: Path, versions: dict[str, str]) -> str | None:
    """None if every file of a generated folder matches its manifest, else what is wrong."""
    try:
        manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
        files, built = dict(manifest["files"]), manifest["versions"]
    except FileNotFoundError:
        return "missing"
    except (OSError, ValueError, KeyError, TypeError):
        return "unreadable or old manifest"
    if built != versions:
        return "made with other versions"
    for name, record in files.items():
        path = folder / name
        try:
            if path.stat().st_size != record["size"]:
                return f"{name} has {path.stat().st_size} bytes, manifest says {record['size']}"
            if cache.sha256_of(path) != record["sha256"]:
                return f"{name} differs from its SHA-256"
        except FileNotFoundError:
            return f"{name} is missing"
        except (OSError, KeyError, TypeError):
            return f"{name} is unreadable"
    return None


def _generated(exe: Path, xml: str, sha: str, root: str, frames: tuple[str, ...],
               force: bool = False) -> Path:
    """Folder of the generated Function files (made by running the generator if absent or
    if it does not match its manifest; always remade when ``force``)."""
    key = hashlib.sha256("\0".join((exe.parent.name, sha, root, *frames)).encode()).hexdigest()
    versions = functions_versions(exe)
    found = cache.existing("functions", key[:24])
    if not force and folder_problem(found, versions) is None:  # even if read-only
        return found
    parent = cache.subfolder("functions")
    folder = parent / key[:24]
    if not force and folder_problem(folder, versions) is None:
        return folder
    with cache.build_lock(folder):
        why = folder_problem(folder, versions)
        if why is None and not force:
            return folder
        if force or why != "missing":
            cache.note(f"cached Pinocchio-CasADi Functions in {folder} are unusable "
                       f"({'do not load' if force else why}); regenerating them")
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=cache.temp_prefix(folder.name)))
        tmp.chmod(0o755)  # mkdtemp makes 0700; the cache is shared like any cache
        try:
            _run_generator(exe, xml, sha, root, frames, tmp, versions)
            if folder.exists() or folder.is_symlink():
                trash = Path(tempfile.mkdtemp(dir=parent, prefix=cache.temp_prefix("trash")))
                os.replace(folder, trash / "old")
                shutil.rmtree(trash, ignore_errors=True)
            os.replace(tmp, folder)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _run_generator(exe: Path, xml: str, sha: str, root: str, frames: tuple[str, ...],
                   out: Path, versions: dict[str, str]) -> None:
    """Run the generator into ``out`` and write its manifest (sizes, SHA-256, versions)."""
    (out / "model.urdf").write_text(xml, encoding="utf-8")
    res = run_child([str(exe), str(out / "model.urdf"), root, str(out), *frames])
    if res.returncode != 0:
        msg = res.stderr.strip().splitlines()[-1] if res.stderr.strip() else "no output"
        raise PinCasadiBuildError(f"the Pinocchio-CasADi generator failed: {msg}")
    files = {p.name: {"size": p.stat().st_size, "sha256": cache.sha256_of(p)}
             for p in sorted(out.iterdir()) if p.is_file()}
    manifest = {"urdf_sha256": sha, "root": root, "frames": list(frames),
                "generator": exe.parent.name, "versions": versions, "files": files}
    cache.atomic_write_bytes(out / "manifest.json", json.dumps(manifest, indent=1).encode())


def paper_vehicle_functions(p: Params = TABLE_II,
                            frames: tuple[str, ...] = ("ee",)) -> PinFunctions:
    """The Functions of the paper's vehicle (the URDF generated from ``p``)."""
    from ..robot import load_robot

    return pinocchio_functions(load_robot(p).urdf_xml, "free-flyer", frames, gravity=p.g)

"""Pinocchio's own algorithms as CasADi Functions, for any URDF, from pip wheels alone.

The PyPI wheel of pin ships no ``pinocchio.casadi``.  This package compiles (once, cached: see
:mod:`qm_pin.pincasadi.build`) a small C++ program that casts the ``ModelTpl<double>`` parsed
from a URDF to ``ModelTpl<casadi::SX>``, runs Pinocchio's templates on SX symbols and saves
``casadi.Function`` files; the Functions of a URDF are cached by the URDF's SHA-256.

>>> from qm_pin.pincasadi import pinocchio_functions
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
import pinocchio as pin

from ..errors import ModelError
from ..interrupt import run_child
from ..params import TABLE_II, Params
from .build import (PinCasadiBuildError, PinCasadiUnavailable, cache_root, generator,
                    toolchain)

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


def _read_urdf(urdf: str | Path) -> str:
    """URDF text of a path, or ``urdf`` itself when it is already XML text."""
    if isinstance(urdf, str) and urdf.lstrip().startswith("<"):
        return urdf
    path = Path(urdf)
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ModelError(f"cannot read URDF {path}: {exc.strerror}") from None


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


def pinocchio_functions(urdf: str | Path, root: str = "free-flyer",
                        frames: tuple[str, ...] | list[str] = ()) -> PinFunctions:
    """Pinocchio's ABA, RNEA, CRBA, NLE, integrate, difference and frame kinematics of ``urdf``.

    ``urdf`` is a path or the URDF text.  Builds the generator on first use (minutes, once per
    environment), then generates the Functions of this URDF once (cached by content hash).
    Raises :class:`PinCasadiUnavailable` (what is missing) when no compiler or header is found,
    :class:`~qm_pin.errors.ModelError` for a bad URDF or an unknown frame.
    """
    xml = _read_urdf(urdf)
    model = parse_model(xml, root)
    frames = tuple(frames)
    for name in frames:
        if not model.existFrame(name):
            raise ModelError(f"the URDF has no frame named '{name}'")
    exe = generator()
    sha = hashlib.sha256(xml.encode()).hexdigest()
    folder = _generated(exe, xml, sha, root, frames)
    fun = {n: ca.Function.load(str(folder / f"{n}.casadi")) for n in _DYNAMICS}
    frame_funs = {n: ca.Function.load(str(folder / f"frame_{i}.casadi"))
                  for i, n in enumerate(frames)}
    return PinFunctions(model=model, root=root, urdf_sha256=sha, frames=frame_funs, **fun)


def _generated(exe: Path, xml: str, sha: str, root: str, frames: tuple[str, ...]) -> Path:
    """Folder of the generated Function files (created by running the generator if absent)."""
    key = hashlib.sha256("\0".join((exe.parent.name, sha, root, *frames)).encode()).hexdigest()
    folder = cache_root() / "functions" / key[:24]
    if (folder / "manifest.json").is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".tmp-"))
    try:
        (tmp / "model.urdf").write_text(xml, encoding="utf-8")
        res = run_child([str(exe), str(tmp / "model.urdf"), root, str(tmp), *frames])
        if res.returncode != 0:
            msg = res.stderr.strip().splitlines()[-1] if res.stderr.strip() else "no output"
            raise PinCasadiBuildError(f"the Pinocchio-CasADi generator failed: {msg}")
        manifest = {"urdf_sha256": sha, "root": root, "frames": list(frames),
                    "generator": exe.parent.name}
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        try:
            os.replace(tmp, folder)
        except OSError:  # another process made the same folder meanwhile: keep theirs
            pass
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return folder


def paper_vehicle_functions(p: Params = TABLE_II,
                            frames: tuple[str, ...] = ("ee",)) -> PinFunctions:
    """The Functions of the paper's vehicle (the URDF generated from ``p``)."""
    from ..robot import load_robot

    return pinocchio_functions(load_robot(p).urdf_xml, "free-flyer", frames)

"""Closed-loop simulation of the paper's controller on the Pinocchio plant (Section III-IV).

Modules: :mod:`.trajectory` (quintics), :mod:`.reference` (phi_d, theta_d from eqs. 56-57,
exact derivatives), :mod:`.controller` (eqs. 55-71), :mod:`.plant` (pin.aba + rotors, RK4),
:mod:`.closed_loop` (the compiled CasADi loop), :mod:`.engines` (time stepping),
:mod:`.api` (the API: SimConfig, simulate), :mod:`.batch` (many perturbed plants or gain
sets in one call: simulate_batch), :mod:`.layout` (named layouts of the flat vectors),
:mod:`.outputs` (files and figure).
"""

from .controller import ControllerConfig
from .outputs import save_results
from .plant import PlantConfig
from .api import SimConfig, SimResult, simulate
from .batch import BatchSimulator, simulate_batch
from .trajectory import Quintic, Reference, paper_reference

__all__ = ["BatchSimulator", "ControllerConfig", "PlantConfig", "Quintic", "Reference",
           "SimConfig", "SimResult", "paper_reference", "save_results", "simulate",
           "simulate_batch"]

"""Model-predictive control in closed loop on the Pinocchio plant (docs/mpc.md).

    from ocp.mpc import run_mpc, MpcConfig, PlantError, Noise
    result = run_mpc(solution)                 # an ocp Solution, a TrajectoryReference,
    result.summary["ee_error_m"]               # or an end-effector target (regulation)

:mod:`ocp.mpc.model` the prediction model and its Gauss-Newton LQ data,
:mod:`ocp.mpc.solver` the receding-horizon solver (compiled once, Riccati of riccati.c),
:mod:`ocp.mpc.estimator` the disturbance estimate (offset-free tracking),
:mod:`ocp.mpc.plant` the plant over one period, :mod:`ocp.mpc.reference` the references,
:mod:`ocp.mpc.run` one episode, :mod:`ocp.mpc.outputs` its files.
"""

from .plant import Noise, PlantError
from .reference import RegulationReference, TrajectoryReference, load_trajectory
from .run import MpcConfig, MpcResult, MpcWeights, run_mpc

__all__ = ["MpcConfig", "MpcResult", "MpcWeights", "Noise", "PlantError",
           "RegulationReference", "TrajectoryReference", "load_trajectory", "run_mpc"]

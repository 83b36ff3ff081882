"""qm-pin: the quadrotor manipulation system of Khalifa, Fanni, Ramadan and Abo-Ismail
("Modeling and Control of a New Quadrotor Manipulation System"), on Pinocchio and CasADi.

Main entry points::

    from qm_pin.params import TABLE_II, Params      # Table II, the single source of numbers
    from qm_pin.robot import load_robot             # Pinocchio model of the generated URDF
    from qm_pin import newton_euler, dynamics       # the paper's hand-derived model
    from qm_pin.validate import cross_validate      # the model against Pinocchio
"""

__version__ = "0.1.0"

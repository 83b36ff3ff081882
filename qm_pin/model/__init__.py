"""The model layer: parameters (Table II), the URDF and its Pinocchio model, kinematics,
the hand-derived dynamics, rigid-body algorithms, thrusters and actuation, the free-flyer Lie
group, and the Pinocchio-CasADi generator.  It imports only :mod:`qm_pin.infra`."""

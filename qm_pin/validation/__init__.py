"""Validation of the model: the hand-derived model against Pinocchio (and its errata),
MuJoCo and the generated Pinocchio-CasADi Functions."""

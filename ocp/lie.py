"""The free-flyer configuration space of the OCP: :mod:`qm_pin.lie` (one home, shared with the
simulator's plant).  The OCP uses :func:`integrate` (unit quaternion kept exactly, smooth
derivatives at zero rotation), :func:`tangent_map`, :func:`configuration_rate` and
:func:`normalize`; sizes of the base come from :data:`BASE_NQ` and :data:`BASE_NV`.
"""

from qm_pin.lie import (BASE_NQ, BASE_NV, configuration_rate, euler_zyx_deg, integrate,
                        normalize, quat_exp, quat_multiply, quat_to_R, se3_integrate,
                        tangent_map)

__all__ = ["BASE_NQ", "BASE_NV", "configuration_rate", "euler_zyx_deg", "integrate",
           "normalize", "quat_exp", "quat_multiply", "quat_to_R", "se3_integrate",
           "tangent_map"]

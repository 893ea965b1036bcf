"""sitl_quad: the paper's nonlinear quadrotor (eq. 12) and its nested stabilizer (eq. 13-16).

Pure parts only here: airframe parameters, the model's right-hand side, the
stabilizer and mixer, and a fixed-step RK4 fleet integrator. The MAVLink
endpoint, the only part that does I/O, builds on :class:`Fleet`.
"""

from sitl_quad.controller import MODE_HOLD, MODE_VELOCITY
from sitl_quad.errors import AirframeError, SitlError
from sitl_quad.model import derivatives
from sitl_quad.params import Airframe, ModelOptions, StabilizerGains
from sitl_quad.sim import Fleet

__all__ = [
    "MODE_HOLD",
    "MODE_VELOCITY",
    "Airframe",
    "AirframeError",
    "Fleet",
    "ModelOptions",
    "SitlError",
    "StabilizerGains",
    "derivatives",
]

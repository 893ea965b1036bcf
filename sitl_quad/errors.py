"""The one exception root of sitl_quad."""

from swarm_core.errors import ParameterError


class SitlError(Exception):
    """Root of every error raised by sitl_quad."""


class AirframeError(SitlError, ParameterError):
    """An airframe, gain or model option is invalid; the message names the field.

    Also a swarm_core ParameterError (and so a ValueError), so callers that
    validate a whole scenario catch one thing.
    """

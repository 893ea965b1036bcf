"""The one exception root of swarm_core.

Callers that embed the laws (the ground station, the scenario runner, the API)
catch :class:`SwarmCoreError` to tell a bad input to the laws apart from a bug.
:class:`ParameterError` is also a :class:`ValueError`, so plain ``except
ValueError`` keeps working for users who do not know our hierarchy.
"""


class SwarmCoreError(Exception):
    """Root of every error raised by swarm_core."""


class ParameterError(SwarmCoreError, ValueError):
    """A parameter or an input array is invalid; the message names it."""

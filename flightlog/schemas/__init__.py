"""The JSON schemas registered in every log file.

``foxglove/`` holds copies of Foxglove's official schemas (MIT, see the
LICENSE there) for the well-known types we write; ``swarm/`` holds our own,
documented field by field. The schema text goes into the MCAP file, so a log
carries its own description and Foxglove can decode it without us.
"""

from __future__ import annotations

import functools
from importlib import resources

FOXGLOVE = (
    "foxglove.PosesInFrame",
    "foxglove.FrameTransforms",
    "foxglove.LocationFix",
    "foxglove.SceneUpdate",
    "foxglove.Log",
)
OURS = (
    "swarm.Mission",
    "swarm.Metrics",
    "swarm.VelocityCommand",
    "swarm.MavlinkPacket",
    "swarm.MavlinkPackets",
)


@functools.cache
def schema_text(name: str) -> bytes:
    """The schema file of ``name`` (e.g. ``foxglove.LocationFix``), as registered in the file."""
    if name not in FOXGLOVE + OURS:
        raise KeyError(f"no schema named {name!r}")
    package, _, short = name.partition(".")
    return resources.files(__package__).joinpath(package, f"{short}.json").read_bytes()

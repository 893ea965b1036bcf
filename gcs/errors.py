"""The one exception root of gcs."""


class GcsError(Exception):
    """Root of every error raised by gcs."""


class RecorderError(GcsError, ValueError):
    """A log file cannot be written, or a write is invalid."""


class LogFileError(GcsError, ValueError):
    """A log file cannot be read or is not one of ours; the message names the file."""


class GeoError(GcsError, ValueError):
    """A geodetic position (home, fix) is out of range."""


class LinkError(GcsError, ValueError):
    """A MAVLink link cannot be opened or its address is malformed; the message names it."""


class CommandError(GcsError):
    """A vehicle answered a command with something other than ACCEPTED, or not at all.

    ``result`` is the MAV_RESULT (None on a time-out); ``command`` the MAV_CMD.
    """

    def __init__(self, message: str, *, command: int, result: int | None) -> None:
        super().__init__(message)
        self.command = command
        self.result = result

"""The one exception root of gcs."""


class GcsError(Exception):
    """Root of every error raised by gcs."""


class RecorderError(GcsError, ValueError):
    """A log file cannot be written, or a write is invalid."""


class LogFileError(GcsError, ValueError):
    """A log file cannot be read or is not one of ours; the message names the file."""


class GeoError(GcsError, ValueError):
    """A geodetic position (home, fix) is out of range."""

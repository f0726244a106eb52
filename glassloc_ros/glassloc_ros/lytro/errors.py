"""Typed errors of the Lytro driver core.

Bad bytes (a malformed protocol message, a corrupt .lfp) raise ``ValueError`` subclasses; a camera that does
not answer raises :class:`CameraTimeoutError` / :class:`CameraConnectionError` (``OSError`` subclasses), so
callers can tell "the data is wrong" from "the link is down" and retry only the latter.
"""

from __future__ import annotations


class LytroError(Exception):
    """Base class of every error raised by ``glassloc_ros.lytro``."""


class ProtocolError(LytroError, ValueError):
    """A protocol message is malformed, oversized, unexpected or answers the wrong command."""


class LfpFormatError(LytroError, ValueError):
    """An .lfp container is malformed (bad magic, truncated, bad JSON, missing section, bad raw size)."""


class LfpIntegrityError(LfpFormatError):
    """An .lfp section's data does not match its sha1 (the file was corrupted in transit or on disk)."""


class DecodeError(LytroError, ValueError):
    """A raw lenslet image or white image cannot be decoded (wrong size, no lens grid found)."""


class CameraConnectionError(LytroError, ConnectionError):
    """The camera closed or refused the connection."""


class CameraTimeoutError(LytroError, TimeoutError):
    """The camera did not answer within the configured timeout."""

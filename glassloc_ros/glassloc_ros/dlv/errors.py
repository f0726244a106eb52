"""Typed errors of the DLV core: bad input is a ValueError subclass with a message a user can act on."""


class DLVInputError(ValueError):
    """The light fields, grid or configuration given to the DLV builder are unusable."""


class VolumeTooLargeError(DLVInputError):
    """The requested workspace grid (or its working memory) exceeds the configured memory budget."""

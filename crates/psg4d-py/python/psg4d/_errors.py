"""Exceptions raised by psg4d. Each carries the Rust error's message."""


class Psg4dError(Exception):
    """Base class of the errors psg4d raises."""


class Psg4dValueError(Psg4dError, ValueError):
    """A file, a value or an option that does not hold what was expected."""


class Psg4dOSError(Psg4dError, OSError):
    """A file or folder that could not be read or written."""

"""Errors the library raises at its boundaries: each message says what was wrong and what to do."""


class SEMMError(Exception):
    """Base class for every error this library raises on purpose."""


class CheckpointError(SEMMError):
    """A model file is missing, unreadable, unsafe, or fits no known architecture."""


class DetailMapError(SEMMError):
    """A displacement map, line map or distance field has the wrong size, dtype or values."""


class InputError(SEMMError):
    """An expression vector, age or other argument is malformed."""


class BackendError(SEMMError):
    """The backend a call needs (torch, or ONNX Runtime) is not installed, or cannot do that call."""

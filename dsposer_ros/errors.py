"""Exceptions of dsposer_ros: one base class, one subclass per concern."""


class DsposerError(Exception):
    """Base class of every error this package raises on purpose."""


class BagError(DsposerError):
    """A bag could not be read or written (missing, corrupt, truncated, unknown type)."""


class DataError(DsposerError):
    """Motion data is malformed: bad BVH, NaN, missing joints or frames, unknown skeleton."""


class ModelError(DsposerError):
    """A model file is missing, unreadable or does not match what the caller expects."""


class DetectionError(DsposerError):
    """Hand detection cannot run on this input (bad image, bad intrinsics, missing model)."""


class InvalidInputError(DsposerError):
    """A message cannot be used (non-finite or huge values, not a rotation); `reason` is the
    short text counted on /diagnostics."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason

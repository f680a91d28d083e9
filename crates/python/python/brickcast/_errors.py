"""The exceptions and the warning brickcast raises. Every message carries the whole error chain, as the
command line prints it (``error: cause: cause``)."""


class Error(Exception):
    """Base class of every brickcast error."""


class ReadError(Error, OSError):
    """A scan could not be read: a missing file, a corrupt or unsupported header, truncated voxel data."""


class ResourceError(Error, OSError):
    """The system refused something: a port for the viewer, a thread pool."""


class InvalidRequest(Error, ValueError):
    """A render setting, a transfer function or a reader option is refused."""


class InvalidArray(Error, ValueError):
    """A numpy array, or the geometry given with it, cannot become a volume."""


class BrickcastWarning(UserWarning):
    """Something the user must know about a scan (non-finite voxels, an assumed orientation)."""

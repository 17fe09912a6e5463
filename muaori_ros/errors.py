"""Exceptions a user can act on; the CLI turns each into a message and exit status 2."""


class MuaoriError(ValueError):
    """Base class for every input or configuration error the stack reports to users."""


class DesignError(MuaoriError):
    """A design string (or design file) that does not follow the text form."""


class LibraryError(MuaoriError):
    """A module library file that is missing a key, has a bad value or an unknown key."""


class StateError(MuaoriError):
    """A state label or (state, pressure) pair that is not valid for a design."""


class PathError(MuaoriError):
    """A pressure path that cannot be planned (margins overlap, goal unreachable)."""


class MessageError(MuaoriError):
    """An interface definition, a message value or serialised bytes that do not fit the types."""


class ParameterError(MuaoriError):
    """A node parameter (or parameter file) with a bad value, type or name."""


class BagError(MuaoriError):
    """A rosbag2 bag that cannot be written, read or repaired."""


class LogError(MuaoriError):
    """A pump log (CSV) that cannot be read at all (single bad rows are reported and skipped)."""


class SceneError(MuaoriError):
    """A scene file that names unknown nodes, parameters or files."""


class SimulationError(MuaoriError):
    """A simulated scene that cannot run: bad plant parameters, or a model assumption that fails."""


class SearchError(MuaoriError):
    """Inverse-design input that cannot be searched: bad targets or search settings."""

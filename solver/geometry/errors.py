from ..errors import ConfigError


class GeometryError(ConfigError):
    """A mesh or shape that cannot be used: not found, unreadable, not closed, self-intersecting."""

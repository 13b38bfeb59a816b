"""The error a user can fix: a bad job file, an impossible box, a particle that escapes.

The command line prints its message without a traceback and exits with status 2.
"""


class UserError(Exception):
    """A problem with the job's input or its physics that the user must fix."""


class ConfigError(UserError):
    """A job file key with a wrong name, type or value."""

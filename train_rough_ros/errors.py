"""The one exception type for user mistakes (bad files, bad parameters, bad bags)."""


class UserError(Exception):
    """A problem with what the user gave us; the CLI prints it as one line and exits 2."""

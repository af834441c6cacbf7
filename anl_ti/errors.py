"""The one error type the CLI turns into a one-line message and exit code 2."""


class AnlError(Exception):
    """Bad input from the user: a file, an option, a checkpoint."""

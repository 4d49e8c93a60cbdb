"""The project's error type: the CLI prints it as one line and exits with code 2."""


class OrchardNavError(Exception):
    """A user-facing error: bad input, a missing file, a broken artefact.

    The message names the thing at fault and what was expected.
    """

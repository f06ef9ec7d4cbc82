"""Errors that the command line reports as one clear line with exit status 2."""


class DflogError(Exception):
    """Bad input or an impossible request: what, where, and what was expected.

    The command line prints ``dflog: error: <message>`` and exits with status 2, no traceback.
    """

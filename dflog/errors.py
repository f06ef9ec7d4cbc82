"""The errors dflog reports as one clear line and an exit status, without a traceback.

    DflogError          bad input or an impossible request              exit status 2
    ├── ConfigError     a rig, blueprint, preset, build option or
    │                   [emulation] table that is wrong                 exit status 3
    ├── RecordingError  a recording that is missing, not MCAP, cut,
    │                   or lacks what was asked of it                   exit status 4
    └── DeviceError     a serial port or device that cannot be opened
                        or does not answer as its protocol says         exit status 5

Every message says what, where (file, line, key, topic or port) and what was expected. Catch
the type, not the wording: the wording may improve, the type is a contract.
"""


class DflogError(Exception):
    """Bad input or an impossible request: what, where, and what was expected.

    The command line prints ``dflog COMMAND: error: <message>`` and exits with ``exit_code``.
    """

    exit_code = 2


class ConfigError(DflogError):
    """A configuration fault: rig, blueprint, filter preset, build option, [emulation] table."""

    exit_code = 3


class RecordingError(DflogError):
    """A bad or broken recording: missing, not MCAP, cut short, or without the asked channel."""

    exit_code = 4


class DeviceError(DflogError):
    """A serial port or device fault: cannot open, no answer, or an answer off the protocol."""

    exit_code = 5

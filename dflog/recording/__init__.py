"""The recording floor: what a recording is (messages, the CDR codec, the contract of channels,
metadata and events) and how it is written, read and recovered. It imports the world floor (a
recording carries its rig and blueprint) and ``dflog.errors``, nothing above."""

"""The recording floor: what a recording is (messages, CDR codec, the channel and event contract) and how it is written, read and recovered. Imports only dflog.errors and libraries."""

"""What the tests share besides fixtures (those are in tests/conftest.py):

- ``support.format``: messages, their mcap_ros2 oracles and a small sample recording
- ``support.view``: the view's drive fixture (a rig, blueprint and recording of known values)
- ``support.devices``: waiting, bounded, for a driver or emulator to get somewhere
- ``support.wire``: a driver and its emulator on virtual time, joined by an in-memory wire
- ``support.components``: skipping (or, in CI, failing) a test whose real component is missing
"""

"""The application floor: the ``dflog`` command line, its commands, the demo and the
benchmarks. It may import everything; nothing imports it."""

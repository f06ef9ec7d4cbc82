"""Drivers of the real sensors: Hokuyo SCIP 2.0 laser, MaxSonar EZ1 ring, odometry, clocks.

Every driver reads its port into its own buffer (``in_waiting or 1`` bytes with a timeout), checks
every checksum, reports what went wrong as events on a :class:`~recorders.drivers.sink.Sink` and
keeps going: a damaged reply costs that reply, an unplugged device costs the time it is away.
"""

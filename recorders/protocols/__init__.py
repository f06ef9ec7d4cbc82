"""Pure wire codecs of the devices (SCIP 2.0; the line protocol of the sonar and odometry
boards), shared by the drivers and the emulators. No I/O."""

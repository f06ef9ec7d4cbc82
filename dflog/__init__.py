"""dflog: record, rebuild, view and measure sonar + laser occupancy-grid maps."""

__version__ = "0.1.0"

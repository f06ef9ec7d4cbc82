"""The options of a build and their defaults: the named readings of the paper it chooses
between (fusion rules, Region II, the conventional baselines, tuning targets), with no numerical
code, so the command line shows them in ``--help`` without loading numpy. Each numerical module
(filters, fusion, conventional, sensor_model) takes its names from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from dflog.errors import ConfigError

DEFAULT_PRESET = "paper"  # the dedicated filters of eq. 10, 11 (analysis/presets/)

FUSION_RULES = ("bayes", "bayes-trust", "max", "layered")
# Chosen by the paired study of recordings/paper-study.toml; its numbers are in
# docs/results/paper-study.md (quoted in docs/study.md).
DEFAULT_FUSION = "bayes-trust"
SONAR_TRUST = (0.2, 0.8)    # eq. 10 keeps sonar occupancy at 0.8
LASER_TRUST = (0.02, 0.98)  # eq. 2's max_occupied

REGION_TWO = ("murphy", "floor")  # Murphy's Region II as printed, or floored at 0.5
# The built-in sensor models (analysis.sensor_model, where others register by name).
DEFAULT_SONAR_MODEL = "cone"
DEFAULT_LASER_MODEL = "beam"

STD_FORMULAS = ("sample", "paper-misprint")  # Table 1's standard deviation

# What ``dflog tune`` searches (analysis.tune): the sensor whose filter is tuned, the score it
# maximises, and the steps of its search grid.
SENSORS = ("sonar", "laser")
TUNING_METRIC_NAMES = ("match", "neg_brier", "roc_auc")
SEARCH_EDGE_STEP = 0.02
SEARCH_OUTPUT_STEP = 0.05

OUTPUTS = ("evidence", "labels")
BASELINES = ("common-threshold", "laser-confirmed")


@dataclass(frozen=True)
class ConventionalParams:
    """The common thresholds, the confirmation neighbourhood (cells, odd) and the output kind."""

    t_occ: float = 0.6
    t_free: float = 0.4
    neighbourhood: int = 3
    output: str = "evidence"

    def __post_init__(self) -> None:
        if not 0.0 <= self.t_free <= self.t_occ <= 1.0:
            raise ConfigError(f"conventional approach: thresholds t_free={self.t_free!r}, "
                              f"t_occ={self.t_occ!r}, expected 0 <= t_free <= t_occ <= 1")
        if not (isinstance(self.neighbourhood, int) and self.neighbourhood >= 1
                and self.neighbourhood % 2 == 1):
            raise ConfigError(f"conventional approach: neighbourhood {self.neighbourhood!r}, "
                              "expected an odd number of cells >= 1")
        if self.output not in OUTPUTS:
            raise ConfigError(f"conventional approach: output {self.output!r}, expected one of "
                              f"{', '.join(OUTPUTS)}")

"""Fusing the (filtered) sonar and laser grids into one map (the last box of the paper's Fig. 3).

The paper never states the operator ("as per layer structure"), so three are offered:

- ``bayes``: independent evidence, a sum of log-odds (eq. 8 applied across sensors, prior 0.5).
  Each known value is first clamped to [epsilon, 1 - epsilon]: the dedicated filters output
  exact 0s and 1s, whose log-odds are infinite (and a 0 against a 1 has no answer).
- ``max``: the more pessimistic (higher occupancy) of the two, as costmap layers combine.
- ``layered``: the laser wherever the laser observed the cell, the sonar elsewhere.

Cells only one sensor observed take that sensor's value (for ``bayes``, clamped); cells neither
observed stay 0.5 and unknown. The default rule is chosen by measurement against the blueprints.
"""

from __future__ import annotations

import numpy as np

from dflog.errors import DflogError

FUSION_RULES = ("bayes", "max", "layered")
DEFAULT_FUSION = "bayes"  # the best mean MATCH over environments #1-#4 (docs/python-api.md)
FUSION_EPSILON = 1e-3


def fuse(sonar_prob: np.ndarray, sonar_known: np.ndarray, laser_prob: np.ndarray,
         laser_known: np.ndarray, rule: str,
         epsilon: float = FUSION_EPSILON) -> tuple[np.ndarray, np.ndarray]:
    """(prob, known) of the fused map by ``rule`` (one of ``FUSION_RULES``)."""
    if rule not in FUSION_RULES:
        raise DflogError(f"fusion rule {rule!r}: unknown, expected one of "
                         f"{', '.join(FUSION_RULES)}")
    if not 0.0 < epsilon < 0.5:
        raise DflogError(f"fusion epsilon {epsilon!r}: expected 0 < epsilon < 0.5")
    sonar_prob, laser_prob = np.asarray(sonar_prob, np.float64), np.asarray(laser_prob,
                                                                            np.float64)
    sonar_known, laser_known = np.asarray(sonar_known, bool), np.asarray(laser_known, bool)
    shapes = {a.shape for a in (sonar_prob, sonar_known, laser_prob, laser_known)}
    if len(shapes) != 1:
        raise DflogError(f"fusion: grids of shapes {sorted(shapes)}, expected one shape")
    known = sonar_known | laser_known
    if rule == "bayes":
        def logodds(prob: np.ndarray, seen: np.ndarray) -> np.ndarray:
            p = np.clip(prob, epsilon, 1.0 - epsilon)
            return np.where(seen, np.log(p / (1.0 - p)), 0.0)

        total = logodds(sonar_prob, sonar_known) + logodds(laser_prob, laser_known)
        prob = 1.0 / (1.0 + np.exp(-total))
    elif rule == "max":
        prob = np.maximum(np.where(sonar_known, sonar_prob, 0.0),
                          np.where(laser_known, laser_prob, 0.0))
    else:
        prob = np.where(laser_known, laser_prob, sonar_prob)
    return np.where(known, prob, 0.5), known

"""Fusing the (filtered) sonar and laser grids into one map (the last box of the paper's Fig. 3).

The paper never states the operator ("as per layer structure", section 8), so four are offered:

- ``bayes``: independent evidence, a sum of log-odds (eq. 8 applied across sensors, prior 0.5).
  Each known value is first clamped to [epsilon, 1 - epsilon]: the dedicated filters output
  exact 0s and 1s, whose log-odds are infinite. Both sensors get the same bounds, so a hard
  disagreement (sonar 1, laser 0) cancels to 0.5 (to rounding).
- ``bayes-trust``: the same sum, but each sensor's values are clamped to its own likelihood
  bounds (``sonar_trust``, ``laser_trust``: (low, high)), so the more trusted sensor wins a hard
  disagreement and a cell only one sensor decided keeps that sensor's bounded belief. The
  default bounds follow from the paper, not from a fit: the laser's are eq. 2's max_occupied
  (0.02, 0.98), a reading "never fully believable"; the sonar's are (0.2, 0.8), the value the
  paper's own sonar filter (eq. 10) gives to the sonar occupancy it keeps.
- ``max``: the more pessimistic (higher occupancy) of the two, as costmap layers combine.
- ``layered``: the paper's "layer structure" read as two stacked layers, ordered by accuracy:
  the sonar LGM at the bottom, the laser LGM on top; a cell takes the top-most layer that
  observed it (the laser wherever the laser observed the cell, the sonar only elsewhere).

Cells only one sensor observed take that sensor's value (for ``bayes``, clamped); cells neither
observed stay 0.5 and unknown. The default rule (``bayes-trust``) is chosen by a paired,
multi-seed measurement against the blueprints (``recordings/paper-study.toml``, docs/study.md).
"""

from __future__ import annotations

import numpy as np

from analysis.options import FUSION_RULES, LASER_TRUST, SONAR_TRUST
from dflog.errors import ConfigError, DflogError

FUSION_EPSILON = 1e-3


def fuse(sonar_prob: np.ndarray, sonar_known: np.ndarray, laser_prob: np.ndarray,
         laser_known: np.ndarray, rule: str, epsilon: float = FUSION_EPSILON,
         sonar_trust: tuple[float, float] = SONAR_TRUST,
         laser_trust: tuple[float, float] = LASER_TRUST) -> tuple[np.ndarray, np.ndarray]:
    """(prob, known) of the fused map by ``rule`` (one of ``FUSION_RULES``); ``sonar_trust``
    and ``laser_trust`` are the (low, high) likelihood bounds of ``bayes-trust``."""
    if rule not in FUSION_RULES:
        raise ConfigError(f"fusion rule {rule!r}: unknown, expected one of "
                          f"{', '.join(FUSION_RULES)}")
    if not 0.0 < epsilon < 0.5:
        raise ConfigError(f"fusion epsilon {epsilon!r}: expected 0 < epsilon < 0.5")
    for name, (low, high) in (("sonar_trust", sonar_trust), ("laser_trust", laser_trust)):
        if not 0.0 < low < 0.5 < high < 1.0:
            raise ConfigError(f"fusion {name} {(low, high)!r}: expected (low, high) with "
                              "0 < low < 0.5 < high < 1")
    sonar_prob, laser_prob = np.asarray(sonar_prob, np.float64), np.asarray(laser_prob,
                                                                            np.float64)
    sonar_known, laser_known = np.asarray(sonar_known, bool), np.asarray(laser_known, bool)
    shapes = {a.shape for a in (sonar_prob, sonar_known, laser_prob, laser_known)}
    if len(shapes) != 1:
        raise DflogError(f"fusion: grids of shapes {sorted(shapes)}, expected one shape")
    known = sonar_known | laser_known
    if rule in ("bayes", "bayes-trust"):
        same = (epsilon, 1.0 - epsilon)
        sonar_bounds, laser_bounds = ((sonar_trust, laser_trust) if rule == "bayes-trust"
                                      else (same, same))
        sonar_p, laser_p = np.clip(sonar_prob, *sonar_bounds), np.clip(laser_prob, *laser_bounds)
        # The log-odds sum as a product: sigmoid(logit a + logit b) = ab / (ab + (1-a)(1-b)),
        # with no logarithm per cell; where one sensor alone observed, its clamped value.
        prob = np.where(laser_known, laser_p, sonar_p)
        both = sonar_known & laser_known
        a, b = sonar_p[both], laser_p[both]
        prob[both] = a * b / (a * b + (1.0 - a) * (1.0 - b))
    elif rule == "max":
        prob = np.maximum(np.where(sonar_known, sonar_prob, 0.0),
                          np.where(laser_known, laser_prob, 0.0))
    else:
        prob = np.where(laser_known, laser_prob, sonar_prob)
    return np.where(known, prob, 0.5), known

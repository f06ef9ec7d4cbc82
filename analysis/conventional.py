"""The conventional baselines ("Stepan approach", the paper's eq. 1): labelled RECONSTRUCTIONS.

Two readings, named by ``BASELINES`` and always reported side by side (``BuildConfig.
conventional_baseline`` picks the one a build's ``conventional`` grid holds):

- ``common-threshold`` (the paper's own framing, section 1: "a common thresholding for different
  sensors"): the one common pair (``t_occ``, ``t_free``) is applied to each LGM exactly as a
  dedicated filter would be (P > t_occ -> 1, P < t_free -> 0, otherwise unchanged; with
  ``output = "labels"`` the undecided cells become 0.5), and the two thresholded LGMs go through
  the same fusion as the DF path (section 5: eq. 1 is applied to the sonar and laser LGMs
  "before final updating"). ``common_threshold_lgm`` is that thresholding.
- ``laser-confirmed`` (below, ``conventional_map``): the laser confirms sonar occupancy within a
  k x k neighbourhood; a strong alternative that is close to the laser map alone.

Eq. 1 is missing from the paper's text and its source (Stepan, Kulich, Preucil, "Robust data
fusion with occupancy grid", IEEE Trans. SMC C 35(1), 2005) could not be obtained. The paper
says only that one common threshold serves all sensors, that thresholding removes local
occlusions, and that an occupied cell of the accurate sensor is combined with a small
neighbourhood of the corresponding cell of the inaccurate sensor. The ``laser-confirmed``
reading rebuilds it as:

1. Threshold each LGM with the one common pair (``t_occ``, ``t_free``): a known cell is
   *occupied* if P > t_occ, *free* if P < t_free, *undecided* otherwise (as are unknown cells).
2. Combine, laser = accurate, sonar = inaccurate, ``k = neighbourhood`` (odd):
   - occupied: the laser says occupied, or the sonar says occupied and a laser-occupied cell lies
     in the k x k neighbourhood centred on the cell (the laser confirms the sonar);
   - free: not occupied, and the laser says free, or the laser is undecided and the sonar says
     free (unconfirmed sonar occupancy where the laser sees free space is dropped);
   - undecided: everything else (e.g. sonar occupancy the laser neither confirms nor sees).
3. Output probabilities (``output``):
   - "evidence" (default): the mean of the probabilities of the sensors whose label agrees
     with the decision (occupied: the laser if occupied, the sonar if occupied and confirmed;
     free: whichever of the two says free); 0.5 for undecided cells.
   - "labels": occupied 1.0, free 0.0, undecided 0.5.
   ``known`` is True where either LGM was observed.
"""

from __future__ import annotations

import numpy as np

from analysis.options import ConventionalParams
from dflog.errors import DflogError
from dflog.world.raster import box_dilation


def conventional_map(sonar_prob: np.ndarray, sonar_known: np.ndarray, laser_prob: np.ndarray,
                     laser_known: np.ndarray,
                     params: ConventionalParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(prob, known) of the reconstructed eq. 1 map (see the module docstring)."""
    params = params or ConventionalParams()
    sonar_prob, laser_prob = np.asarray(sonar_prob, np.float64), np.asarray(laser_prob,
                                                                            np.float64)
    sonar_known, laser_known = np.asarray(sonar_known, bool), np.asarray(laser_known, bool)
    shapes = {a.shape for a in (sonar_prob, sonar_known, laser_prob, laser_known)}
    if len(shapes) != 1:
        raise DflogError(f"conventional approach: grids of shapes {sorted(shapes)}, expected "
                         "one shape")
    sonar_occ = sonar_known & (sonar_prob > params.t_occ)
    sonar_free = sonar_known & (sonar_prob < params.t_free)
    laser_occ = laser_known & (laser_prob > params.t_occ)
    laser_free = laser_known & (laser_prob < params.t_free)
    laser_undecided = ~laser_occ & ~laser_free

    near_laser_occ = box_dilation(laser_occ, params.neighbourhood)
    sonar_confirmed = sonar_occ & near_laser_occ
    occupied = laser_occ | sonar_confirmed
    free = ~occupied & (laser_free | (laser_undecided & sonar_free))

    prob = np.full(sonar_prob.shape, 0.5)
    if params.output == "labels":
        prob[occupied] = 1.0
        prob[free] = 0.0
    else:
        for decided, laser_part, sonar_part in ((occupied, laser_occ, sonar_confirmed),
                                                (free, laser_free, sonar_free)):
            total = np.where(laser_part, laser_prob, 0.0) + np.where(sonar_part, sonar_prob, 0.0)
            count = laser_part.astype(np.int8) + sonar_part.astype(np.int8)
            prob[decided] = total[decided] / count[decided]
    return prob, sonar_known | laser_known


def common_threshold_lgm(prob: np.ndarray, known: np.ndarray,
                         params: ConventionalParams | None = None) -> np.ndarray:
    """One LGM thresholded with the common pair, the ``common-threshold`` baseline's first step:
    P > t_occ -> 1, P < t_free -> 0, otherwise unchanged ("evidence") or 0.5 ("labels"); cells
    never observed are left untouched. The same pair serves every sensor (the paper's eq. 1 as
    its section 1 frames it)."""
    params = params or ConventionalParams()
    prob, known = np.asarray(prob, np.float64), np.asarray(known, bool)
    if prob.shape != known.shape:
        raise DflogError(f"common threshold: grid {prob.shape} and known mask {known.shape}, "
                         "expected one shape")
    out = prob.copy() if params.output == "evidence" else np.where(known, 0.5, prob)
    out[known & (prob > params.t_occ)] = 1.0
    out[known & (prob < params.t_free)] = 0.0
    return out

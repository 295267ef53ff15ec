"""The simulator's calibration targets: octahedral corner reflectors (radcal.reflector) with foam blocks.

The geometry and radar cross-section live in radcal.reflector, shared with the front end and the
calibration; this module keeps the simulator's own names for them and the target builds it draws.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from radcal.reflector import (  # noqa: F401  (re-exported: the simulator's names)
    DEFAULT_FOAM_BLOCKS,
    OCTANT_AXES,
    SPEED_OF_LIGHT_M_S,
    TRIHEDRAL_LOBE_HALF_POWER_DEG,
    box_mesh,
    catch_rain_rotation,
    reflector_rcs_m2,
    target_transform,
    trihedral_peak_rcs_m2,
)
from radcal.reflector import reflector_mesh as _reflector_mesh

FloatArray = NDArray[np.float64]

FOAM_BLOCKS = DEFAULT_FOAM_BLOCKS
"""Polystyrene blocks on two sides of the reflector (paper, fig. 1): lidar-visible, radar-transparent."""


def reflector_mesh(circumradius_m: float, foam: bool = True) -> tuple[FloatArray, NDArray[np.int32], NDArray[np.int32]]:
    """radcal.reflector.reflector_mesh with the default foam blocks (foam=True) or none."""
    return _reflector_mesh(circumradius_m, FOAM_BLOCKS if foam else ())

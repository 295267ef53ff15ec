"""The simulator's calibration targets: octahedral (or trihedral) corner reflectors (radcal.reflector) with foam blocks.

The geometry and radar cross-section live in radcal.reflector, shared with the front end and the
calibration; this module keeps the simulator's own names for them and the target builds it draws.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from radcal.reflector import (  # noqa: F401  (re-exported: the simulator's names)
    DEFAULT_FOAM_BLOCKS,
    OCTANT_AXES,
    SPEED_OF_LIGHT_M_S,
    TRIHEDRAL_LOBE_HALF_POWER_DEG,
    Box,
    ReflectorKind,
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


@dataclass(frozen=True)
class TargetBuild:
    """One way of building the target: foam boxes (units of the circumradius) and the stand."""

    foam_blocks: tuple[Box, ...]
    stand: Literal["mast", "tripod", "post"] = "mast"  # post: a thick square-ish post (8 cm across), no legs
    kind: ReflectorKind = "octahedral"


_SMALL_OFFSET: tuple[Box, ...] = (((0.15, -0.35, 0.0), (0.6, 0.1, 0.45)),)  # rests on the xy plate, off the apex
_ONE_LARGE: tuple[Box, ...] = (((-0.2, -0.6, -0.6), (1.1, 0.6, 0.6)),)  # swallows the apex and a third of the plates
_TWO_OTHER: tuple[Box, ...] = (((0.0, -0.4, -0.3), (0.8, 0.4, 0.3)), ((-0.6, -0.9, -0.4), (0.3, -0.5, 0.4)))
_THREE: tuple[Box, ...] = (*DEFAULT_FOAM_BLOCKS, ((-0.9, -0.3, -0.3), (-0.4, 0.3, 0.3)))
_CUP: tuple[Box, ...] = (((-0.75, 0.05, 0.05), (-0.05, 0.8, 0.55)),)  # one block in a cup, off the apex (session 24)
# Session 34, for fresh held-out builds: a small block round the -x axis and one deep in a lower cup.
_COLLAR: tuple[Box, ...] = (((-0.9, -0.25, -0.25), (-0.35, 0.25, 0.25)), ((0.25, 0.25, -0.85), (0.65, 0.65, -0.3)))
_TRIHEDRAL_BASE: tuple[Box, ...] = (((0.05, 0.05, -0.3), (0.75, 0.75, 0.0)),)  # a foam base behind the xy plate

TARGET_BUILDS: dict[str, TargetBuild] = {
    "default": TargetBuild(DEFAULT_FOAM_BLOCKS),
    "no_foam": TargetBuild(()),
    "foam_small_offset": TargetBuild(_SMALL_OFFSET),
    "foam_one_large": TargetBuild(_ONE_LARGE),
    "foam_two_other": TargetBuild(_TWO_OTHER),
    "foam_three": TargetBuild(_THREE),
    "tripod": TargetBuild(DEFAULT_FOAM_BLOCKS, "tripod"),
    "foam_two_other_tripod": TargetBuild(_TWO_OTHER, "tripod"),
    "foam_one_large_tripod": TargetBuild(_ONE_LARGE, "tripod"),
    "trihedral": TargetBuild((), "mast", "trihedral"),  # bare plates, axis level (radcal.reflector.mounting_rotation)
    "trihedral_tripod": TargetBuild((), "tripod", "trihedral"),
    # Session 24, for fresh held-out builds (benchmarks/bench_targets.py): a new foam layout and stand.
    "foam_cup_post": TargetBuild(_CUP, "post"),
    "trihedral_post": TargetBuild((), "post", "trihedral"),
    # Session 34, for fresh held-out builds: two more foam layouts.
    "foam_collar_tripod": TargetBuild(_COLLAR, "tripod"),
    "trihedral_backed": TargetBuild(_TRIHEDRAL_BASE, "mast", "trihedral"),
}
"""The `targets.build` choices of radcal.sim.presets.TargetBuildSpec (issue 16: targets as people build them)."""


def build_mesh(circumradius_m: float, build: TargetBuild, foam: bool = True) -> tuple[FloatArray, NDArray[np.int32], NDArray[np.int32]]:
    """The reflector of `build` (part 0 metal, 1 foam); foam=False drops its foam (SceneSpec.foam)."""
    return _reflector_mesh(circumradius_m, build.foam_blocks if foam else (), build.kind)

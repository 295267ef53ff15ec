"""Checks of a calibration result against what the user gave (issue 9: say so, suggest what to check)."""

from __future__ import annotations

import numpy as np

from radcal.geometry import rotation_angle_deg

FAR_GUESS_DEG = 10.0
FAR_GUESS_M = 0.5


def initial_guess_warning(T_initial: np.ndarray, T_result: np.ndarray) -> str | None:
    """A warning when the calibrated T_radar_lidar is more than 10 degrees or 0.5 m from the
    initial guess. The calibration core converges from far guesses (the paper preset: from 45 and
    180 degrees of yaw and 0.8 m of x to the same answer), but the front end pairs each radar return
    with the target nearest where the guess puts it, so a guess that far off may have paired wrong
    returns or missed targets: the user should fix the guess and run the front end again."""
    T_initial = np.asarray(T_initial, dtype=float)
    T_result = np.asarray(T_result, dtype=float)
    angle = rotation_angle_deg(T_initial[:3, :3], T_result[:3, :3])
    dist = float(np.linalg.norm(T_initial[:3, 3] - T_result[:3, 3]))
    if angle <= FAR_GUESS_DEG and dist <= FAR_GUESS_M:
        return None
    return (f"the calibrated extrinsic is {angle:.1f} deg and {dist:.2f} m from the initial guess (more than "
            f"{FAR_GUESS_DEG:g} deg or {FAR_GUESS_M:g} m): check initial_guess (degrees and metres, the direction "
            "T_radar_lidar that maps lidar points into the radar frame, the sign of yaw), then set it to this "
            "result and run the radar stage again: its returns were paired with targets near where the guess put them")

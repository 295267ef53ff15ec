"""Reflector returns with the held-out radar physics (RadarModelSpec.rcs_model, .ground,
.target_gain_spread_db); radcal.sim.radar uses it whenever one of them is switched on.

Paths. With the ground `two_ray`, the field at the target is the direct wave plus the wave
reflected by the ground z = 0 (coming from the radar's mirror image), and the same on the way
back, so four paths: direct-direct, direct-image, image-direct and image-image, each with the
antenna gain at its own ray's elevation, the reflection coefficient Gamma of each bounce, its
path length and the reflector's scattering amplitude for its pair of directions. A corner
reflector sends light back where it came from: a path lit from one direction and seen from
another (the cross paths, bistatic angle about twice the grazing angle) gets the monostatic
amplitude at the bisector times the retro beam's Airy factor (radcal.sim.rcs_po.retro_beam_factor).

Gamma (Fresnel, smooth dielectric, relative permittivity eps = eps' - j eps'', grazing angle g):
    horizontal  (sin g - sqrt(eps - cos^2 g)) / (sin g + sqrt(eps - cos^2 g))
    vertical    (eps sin g - sqrt(eps - cos^2 g)) / (eps sin g + sqrt(eps - cos^2 g))
times exp(-(2 k h sin g)^2 / 2) for an rms roughness h (the coherent part; Ament).

Per-reflector gain: every reflector of a scene gets an offset N(0, target_gain_spread_db) dB
(manufacturing, dents, paint), drawn from the scene's target poses, so the same seed gives the
same offsets in a dataset and in its direct problem.
"""

from __future__ import annotations

import zlib
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from radcal.antenna import pattern_gain
from radcal.sim.rcs_po import reflector_scattering_m, retro_beam_factor
from radcal.sim.targets import reflector_rcs_m2

if TYPE_CHECKING:
    from radcal.sim.presets import GroundSpec
    from radcal.sim.radar import RadarSimulator

FloatArray = NDArray[np.float64]
_MIRROR = np.array([1.0, 1.0, -1.0])


def fresnel_reflection(grazing_rad: FloatArray, ground: GroundSpec, polarisation: str, wavelength_m: float) -> NDArray[np.complex128]:
    """Coherent reflection coefficient of the ground at the grazing angles (rad)."""
    eps = complex(ground.permittivity, -ground.permittivity_imag)
    s, c = np.sin(grazing_rad), np.cos(grazing_rad)
    root = np.sqrt(eps - c**2 + 0j)
    if polarisation == "horizontal":
        gamma = (s - root) / (s + root)
    else:
        gamma = (eps * s - root) / (eps * s + root)
    g = (4.0 * np.pi / wavelength_m * ground.roughness_m * s) ** 2
    return gamma * np.exp(-0.5 * g)


def target_gain_offsets_db(T_scene_target: FloatArray, spread_db: float) -> FloatArray:
    """Per-reflector gain offsets (dB), fixed by the scene's target poses (hence by the seed)."""
    if spread_db <= 0:
        return np.zeros(len(T_scene_target))
    seed = zlib.crc32(np.ascontiguousarray(T_scene_target, dtype=float).tobytes())
    return np.random.default_rng([seed, 17]).normal(0.0, spread_db, len(T_scene_target))


def _e_field(z_radar: FloatArray, toward_radar: FloatArray, polarisation: str) -> FloatArray:
    """Unit E-field of a linear polarisation fixed in the radar frame, across the line of sight."""
    h = np.cross(z_radar, toward_radar)
    h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)
    return h if polarisation == "horizontal" else np.cross(toward_radar, h)


def _amplitude(sim: RadarSimulator, R_target: FloatArray, z_radar: FloatArray, u_in: FloatArray, u_out: FloatArray) -> FloatArray:
    """Scattering amplitude (m, signed; sigma = S^2) lit from u_in, seen from u_out (scene, unit)."""
    spec = sim.spec
    bis = u_in + u_out
    bis /= np.linalg.norm(bis, axis=1, keepdims=True)
    v_t = np.einsum("nji,nj->ni", R_target, bis)  # R^T b: the bisector in the target frame
    a = sim.scene.circumradius_m
    if spec.rcs_model == "physical_optics":
        e_t = np.einsum("nji,nj->ni", R_target, _e_field(z_radar, bis, spec.polarisation))
        S = reflector_scattering_m(v_t, a, sim.wavelength_m, e_t, bounces=tuple(spec.rcs_bounces), kind=sim.scene.target_kind)
        area = np.abs(S) * sim.wavelength_m / (2.0 * np.sqrt(np.pi))
    else:
        S = -np.sqrt(reflector_rcs_m2(v_t, a, spec.frequency_hz, spec.rcs_floor_db, sim.scene.target_kind))
        area = np.full(len(S), a**2 / np.sqrt(3.0))
    if u_in is u_out:
        return S
    bistatic = np.arccos(np.clip(np.einsum("ni,ni->n", u_in, u_out), -1.0, 1.0))
    return S * retro_beam_factor(bistatic, area, sim.wavelength_m)


def target_returns(sim: RadarSimulator, T_rows: FloatArray) -> list[tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray]]:
    """(rows, range_m, power, phase) per path of every reflector of the scene in one scan."""
    spec = sim.spec
    T_t = sim.scene.T_scene_target
    centres = T_t[:, :3, 3]
    rows, k = sim._candidate_pairs(centres, T_rows)
    gain = 10.0 ** (target_gain_offsets_db(T_t, spec.target_gain_spread_db)[k] / 20.0)
    gain = gain * np.sqrt(sim.occlusion_factor(T_rows, centres))[k]  # walls and vehicles in the way
    R_target, z_radar = T_t[k, :3, :3], T_rows[rows, :3, 2]
    direct = sim._legs(T_rows, rows, centres[k])
    u_direct = direct["to_radar"]
    legs: dict[str, tuple[dict[str, FloatArray], FloatArray, NDArray[np.complex128] | None]] = {"direct": (direct, u_direct, None)}
    if spec.ground.kind == "two_ray":
        image = sim._legs(T_rows, rows, centres[k] * _MIRROR)
        # the ray from the target to the ground heads for the radar's image: the image leg's
        # direction, mirrored back up
        u_image = image["to_radar"] * _MIRROR
        radar_z = T_rows[rows, 2, 3]
        grazing = np.arcsin(np.clip((radar_z + centres[k, 2]) / np.maximum(image["range"], 1e-9), 0.0, 1.0))
        legs["image"] = (image, u_image, fresnel_reflection(grazing, spec.ground, spec.polarisation, sim.wavelength_m))

    g_az = sim.azimuth_two_way(direct["daz"])  # both legs share the azimuth (the image lies under the target)
    out = []
    for l_out, u_out, gamma_out in legs.values():
        for l_back, u_back, gamma_back in legs.values():
            S = _amplitude(sim, R_target, z_radar, u_out, u_back)
            g_el = pattern_gain(spec.elevation_pattern, l_out["el"]) * pattern_gain(spec.elevation_pattern, l_back["el"])
            amp = np.sqrt(sim.k_counts * g_az * g_el) * S * gain / np.maximum(l_out["range"] * l_back["range"], 0.25)
            amp = amp * (1.0 if gamma_out is None else gamma_out) * (1.0 if gamma_back is None else gamma_back)
            path_m = l_out["range"] + l_back["range"]
            out.append((rows, path_m / 2.0, np.abs(amp) ** 2, 2.0 * np.pi * path_m / sim.wavelength_m + np.angle(amp)))
    return out

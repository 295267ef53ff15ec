"""Corruptions of a clean simulated problem, each returning the corrupted problem and the obs_ids
that are wrong (for the outlier tests and benchmarks).

- wrong_associations: at stops that see two or more targets, pairs of observations swap their
  T_lidar_target (the radar return paired with another target's lidar pose), until `fraction` of
  the observations are wrong;
- ghosts: `fraction` extra observations, each a copy of a real one whose radar centre (and its
  cells) sits 1-3 m beyond the target and up to 2 degrees off in azimuth, 12 dB weaker (a
  multipath return paired with the target's lidar pose);
- moved_target: one reflector of one scene has its lidar pose shifted by `shift_m` horizontally
  at every stop (the lidar map from before it was moved, the radar after).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from radcal.types import CalibrationProblem


def wrong_associations(p: CalibrationProblem, fraction: float, rng: np.random.Generator
                       ) -> tuple[CalibrationProblem, list[int]]:
    by_stop: dict[tuple[str, int], list[int]] = {}
    for k, (s, st) in enumerate(zip(p.scene, p.stop)):
        by_stop.setdefault((s, int(st)), []).append(k)
    stops = [rows for rows in by_stop.values() if len(rows) >= 2]
    order = rng.permutation(len(stops))
    T = p.T_lidar_target.copy()
    bad: list[int] = []
    for i in order:
        if len(bad) >= round(fraction * p.num_observations):
            break
        a, b = rng.choice(stops[i], 2, replace=False)
        T[a], T[b] = p.T_lidar_target[b], p.T_lidar_target[a]
        bad += [int(p.obs_id[a]), int(p.obs_id[b])]
    return dataclasses.replace(p, T_lidar_target=T), bad


def ghosts(p: CalibrationProblem, fraction: float, rng: np.random.Generator) -> tuple[CalibrationProblem, list[int]]:
    assert p.sample_obs_index is not None and p.sample_xyz_radar is not None and p.sample_energy is not None
    K = p.num_observations
    n = int(round(fraction * K))
    src = rng.choice(K, n, replace=False)
    dr = rng.uniform(1.0, 3.0, n)
    daz = np.radians(rng.uniform(-2.0, 2.0, n))
    new_ids = np.arange(n) + int(p.obs_id.max()) + 1
    xyz, obs, energy = [p.sample_xyz_radar], [p.sample_obs_index], [p.sample_energy]
    for i, k in enumerate(src):
        m = p.sample_obs_index == k
        r = np.linalg.norm(p.sample_xyz_radar[m, :2], axis=1) + dr[i]
        a = np.arctan2(p.sample_xyz_radar[m, 1], p.sample_xyz_radar[m, 0]) + daz[i]
        xyz.append(np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)], 1))
        obs.append(np.full(int(m.sum()), K + i))
        energy.append(np.maximum(p.sample_energy[m] - 24.0, 0.0))  # 12 dB weaker (half-dB units)
    q = dataclasses.replace(
        p, obs_id=np.concatenate([p.obs_id, new_ids]), scene=p.scene + tuple(p.scene[k] for k in src),
        stop=np.concatenate([p.stop, p.stop[src]]), target=np.concatenate([p.target, p.target[src]]),
        T_lidar_target=np.concatenate([p.T_lidar_target, p.T_lidar_target[src]]),
        radar_range_m=np.concatenate([p.radar_range_m, p.radar_range_m[src] + dr]),
        radar_azimuth_rad=np.concatenate([p.radar_azimuth_rad, p.radar_azimuth_rad[src] + daz]),
        sample_xyz_radar=np.concatenate(xyz), sample_obs_index=np.concatenate(obs), sample_energy=np.concatenate(energy),
    )
    return q, [int(i) for i in new_ids]


def moved_target(p: CalibrationProblem, shift_m: float) -> tuple[CalibrationProblem, list[int]]:
    scene, target = p.scene[0], int(p.target[0])
    rows = [k for k in range(p.num_observations) if p.scene[k] == scene and int(p.target[k]) == target]
    T = p.T_lidar_target.copy()
    T[rows, 0, 3] += 0.6 * shift_m
    T[rows, 1, 3] += 0.8 * shift_m
    return dataclasses.replace(p, T_lidar_target=T), [int(p.obs_id[k]) for k in rows]

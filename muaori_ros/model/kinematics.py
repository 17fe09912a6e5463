"""Module frames and chain composition (docs/model.md, section 3), scalar and batched.

A module's top frame relative to its bottom frame: translate by `h + u_z` along z, twist by
`chi = c (alpha + phi)` about z, then rotate the whole top frame by `theta` about the hinge
line (bottom edge of the modified panel: through `a n_f`, along `n_f x z`), which tips the top
away from the panel. A rotation about an offset axis is well conditioned at theta = 0, so
there is no special case there. The next module's bottom frame is this module's top frame.

The scalar path (`module_transform`, `chain_frames_floats`, on plain floats) is written for
reading; the batched path (`module_transforms`, `compose_chains`) evaluates many designs x
configurations with numpy in structure-of-arrays form. Tests hold them to the same numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class Geometry:
    height_mm: float
    alpha_deg: float
    apothem_mm: float


def face_angle_rad(face: int) -> float:
    """Direction of side `face`'s outward normal: side 1 along +x, counter-clockwise 60 deg steps."""
    return math.radians(60.0 * (face - 1))


def module_transform(geometry: Geometry, u_z_mm: float, theta_deg: float, phi_deg: float,
                     chirality: int, face: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(R, t): the module's top frame in its bottom frame (mm)."""
    rotation, translation = module_transform_floats(geometry, u_z_mm, theta_deg, phi_deg,
                                                    chirality, face)
    return np.array(rotation), np.array(translation)


def module_transform_floats(geometry: Geometry, u_z_mm: float, theta_deg: float, phi_deg: float,
                            chirality: int, face: int | None):
    """`module_transform` on plain floats: R as three row tuples, t as a tuple.

    The estimator and the markers evaluate one pose per message; on 3 x 3 matrices numpy's
    per-call cost is most of the work, so the scalar chain stays in floats."""
    chi = chirality * math.radians(geometry.alpha_deg + phi_deg)
    c, s = math.cos(chi), math.sin(chi)
    rotation = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    translation = (0.0, 0.0, geometry.height_mm + u_z_mm)
    if face is None or theta_deg == 0.0:
        return rotation, translation
    hinge_point, k, kk = _hinge(face, geometry.apothem_mm)
    theta = math.radians(theta_deg)
    ct, st = math.cos(theta), math.sin(theta)
    vt = 1.0 - ct
    (k0, k1, k2), (q0, q1, q2) = k, kk
    bend = ((1.0 + st * k0[0] + vt * q0[0], st * k0[1] + vt * q0[1], st * k0[2] + vt * q0[2]),
            (st * k1[0] + vt * q1[0], 1.0 + st * k1[1] + vt * q1[1], st * k1[2] + vt * q1[2]),
            (st * k2[0] + vt * q2[0], st * k2[1] + vt * q2[1], 1.0 + st * k2[2] + vt * q2[2]))
    hx, hy, hz = hinge_point
    mx, my, mz = _apply(bend, (translation[0] - hx, translation[1] - hy, translation[2] - hz))
    return _matmul(bend, rotation), (hx + mx, hy + my, hz + mz)


def _apply(m, v):
    (a, b, c), (d, e, f), (g, h, i) = m
    x, y, z = v
    return (a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z)


def _matmul(m, n):
    (a, b, c), (d, e, f), (g, h, i) = m
    (p, q, r), (s, t, u), (v, w, x) = n
    return ((a * p + b * s + c * v, a * q + b * t + c * w, a * r + b * u + c * x),
            (d * p + e * s + f * v, d * q + e * t + f * w, d * r + e * u + f * x),
            (g * p + h * s + i * v, g * q + h * t + i * w, g * r + h * u + i * x))


@lru_cache(maxsize=64)
def _hinge(face: int, apothem_mm: float):
    """Hinge point, cross-product matrix K of the hinge axis n_f x z and K @ K for side
    `face`, as tuples (cached: they depend only on the side)."""
    angle = face_angle_rad(face)
    nx, ny = math.cos(angle), math.sin(angle)
    x, y, z = ny, -nx, 0.0        # n_f x z: positive theta tips away from n_f
    k = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    return (apothem_mm * nx, apothem_mm * ny, 0.0), k, _matmul(k, k)


def chain_frames_floats(transforms) -> list:
    """Compose `module_transform_floats` results bottom to top: every top frame in the base."""
    frames: list = []
    _compose_floats(transforms, frames)
    return frames


def chain_tip_floats(transforms) -> tuple[float, float, float]:
    """The top frame's origin: `chain_frames_floats(...)[-1][1]`, without the frames."""
    return _compose_floats(transforms, None)


def _compose_floats(transforms, frames: list | None) -> tuple[float, float, float]:
    """The chain's composition, each frame appended to `frames` (if given); the last origin.

    `_apply` and `_matmul` written out (the same products and sums in the same order):
    the estimator composes a 12-module chain ten times a second."""
    a, b, c, d, e, f, g, h, i = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    for ((p, q, r), (s, t, u), (v, w, x)), (tx, ty, tz) in transforms:
        px, py, pz = (px + (a * tx + b * ty + c * tz), py + (d * tx + e * ty + f * tz),
                      pz + (g * tx + h * ty + i * tz))
        a, b, c, d, e, f, g, h, i = (a * p + b * s + c * v, a * q + b * t + c * w, a * r + b * u + c * x,
                                     d * p + e * s + f * v, d * q + e * t + f * w, d * r + e * u + f * x,
                                     g * p + h * s + i * v, g * q + h * t + i * w, g * r + h * u + i * x)
        if frames is not None:
            frames.append((((a, b, c), (d, e, f), (g, h, i)), (px, py, pz)))
    return px, py, pz


def module_transforms(geometry: Geometry, u_z_mm, theta_deg, phi_deg, chirality,
                      face_angle, bent) -> tuple[np.ndarray, np.ndarray]:
    """Batched `module_transform`: broadcastable arrays in, (R (...,3,3), t (...,3)) out.

    `face_angle` is the normal direction in radians (any value where `bent` is False);
    `bent` marks modules with a modified panel (K modules never bend).
    """
    u_z_mm, theta_deg, phi_deg, chirality, face_angle, bent = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (u_z_mm, theta_deg, phi_deg, chirality,
                                               face_angle, bent)))
    chi = chirality * np.radians(geometry.alpha_deg + phi_deg)
    theta = np.where(bent != 0.0, np.radians(theta_deg), 0.0)
    cz, sz = np.cos(chi), np.sin(chi)
    nx, ny = np.cos(face_angle), np.sin(face_angle)
    ct, st = np.cos(theta), np.sin(theta)
    vt = 1.0 - ct  # fine at small angles: no cancellation matters at the 1e-12 level here
    # Rodrigues about k = n x z = (ny, -nx, 0).
    kx, ky = ny, -nx
    bend = np.empty(theta.shape + (3, 3))
    bend[..., 0, 0] = ct + kx * kx * vt
    bend[..., 0, 1] = kx * ky * vt
    bend[..., 0, 2] = ky * st
    bend[..., 1, 0] = kx * ky * vt
    bend[..., 1, 1] = ct + ky * ky * vt
    bend[..., 1, 2] = -kx * st
    bend[..., 2, 0] = -ky * st
    bend[..., 2, 1] = kx * st
    bend[..., 2, 2] = ct
    twist = np.zeros(theta.shape + (3, 3))
    twist[..., 0, 0], twist[..., 0, 1] = cz, -sz
    twist[..., 1, 0], twist[..., 1, 1] = sz, cz
    twist[..., 2, 2] = 1.0
    a = geometry.apothem_mm
    hinge = np.stack([a * nx, a * ny, np.zeros_like(nx)], axis=-1)
    straight = np.zeros(theta.shape + (3,))
    straight[..., 2] = geometry.height_mm + u_z_mm
    rotation = bend @ twist
    translation = hinge + np.einsum("...ij,...j->...i", bend, straight - hinge)
    return rotation, translation


def compose_chains(rotations: np.ndarray, translations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compose (..., n, 3, 3) / (..., n, 3) module transforms along axis -3 / -2, bottom first."""
    rotation = rotations[..., 0, :, :]
    position = translations[..., 0, :]
    for k in range(1, rotations.shape[-3]):
        position = position + np.einsum("...ij,...j->...i", rotation, translations[..., k, :])
        rotation = rotation @ rotations[..., k, :, :]
    return rotation, position


def tip_metrics(tip_mm, height_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(||d|| / h, theta_act in degrees: angle between d and +z) for tips of shape (..., 3)."""
    tip_mm = np.asarray(tip_mm, dtype=float)
    norm = np.linalg.norm(tip_mm, axis=-1)
    lateral = np.hypot(tip_mm[..., 0], tip_mm[..., 1])
    return norm / height_mm, np.degrees(np.arctan2(lateral, tip_mm[..., 2]))

"""A small synthetic X-ray sequence with known 3-D flaws, for the inspection tests.

Not a physical simulation (that is epiray.simulation): a smooth "casting" grey level, the
dark field outside the intensifier, an open bright window, Gaussian blobs at the projections
of known 3-D points, single-view false blobs at random places, and noise.
"""

from __future__ import annotations

import numpy as np

from epiray import HyperbolicModel, Pose

SIZE = (768, 572)
TRUE_POINTS = np.array([[-48.1, -0.9, -20.0], [-60.0, -40.0, -15.0], [-75.0, -85.0, -25.0]])


def synthetic_poses(n_frames: int = 12, first_deg: float = 35.0, step_deg: float = 5.0):
    """C0001-like poses: rotation about the casting z axis in ``step_deg`` steps."""
    return [Pose.from_manipulator(1.2677528, 88.00538, 510.00017, 0.031939525, 0.0,
                                  np.deg2rad(first_deg + k * step_deg))
            for k in range(n_frames)]


def blob(image: np.ndarray, centre, amplitude: float, sigma: float) -> None:
    """Add a Gaussian blob in place."""
    h, w = image.shape
    yy, xx = np.mgrid[:h, :w]
    image += amplitude * np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2)
                                / (2 * sigma ** 2))


def synthetic_sequence(n_frames: int = 12, *, seed: int = 0, amplitude: float = 10.0,
                       false_blobs: int = 3, noise: float = 1.5, points=TRUE_POINTS,
                       first_deg: float = 35.0, step_deg: float = 5.0):
    """Images (uint8), poses, model and the true 3-D points of a synthetic sequence
    (rotation in ``step_deg`` steps).

    Returns
    -------
    images : dict frame -> ndarray (572, 768) uint8
    poses : dict frame -> Pose
    model : HyperbolicModel
    truth : dict frame -> (K, 4) boxes of the true flaws visible in the frame
    """
    rng = np.random.default_rng(seed)
    model = HyperbolicModel.c0001()
    w, h = SIZE
    yy, xx = np.mgrid[:h, :w]
    base = 90.0 + 0.04 * xx + 0.03 * yy
    base[(xx - 384) ** 2 + (yy - 286) ** 2 > 370 ** 2] = 12.0  # outside the field
    base[450:, 600:] = 200.0  # an open window (no material)
    images, poses, truth = {}, {}, {}
    for k, pose in enumerate(synthetic_poses(n_frames, first_deg, step_deg), start=1):
        image = base.copy()
        centres = model.project(points, pose, on_invalid="nan")
        inside = np.isfinite(centres).all(axis=1)
        inside &= (centres[:, 0] > 20) & (centres[:, 0] < 580)
        inside &= (centres[:, 1] > 20) & (centres[:, 1] < 430)
        for c in centres[inside]:
            blob(image, c, amplitude, 2.5)
        for _ in range(false_blobs):
            blob(image, rng.uniform([40, 40], [560, 420]), amplitude, 2.5)
        image += rng.normal(0.0, noise, image.shape)
        images[k] = np.clip(np.rint(image), 0, 255).astype(np.uint8)
        poses[k] = pose
        truth[k] = np.concatenate([centres[inside] - 7, centres[inside] + 7], axis=1)
    return images, poses, model, truth

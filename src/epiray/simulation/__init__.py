"""X-ray simulation: phantoms, Beer-Lambert ray casting through the imaging models, detector.

API (stable)
------------
Phantoms live in their own coordinates (mm); a view's ``Pose`` maps them to X-ray coordinates.

- ``HolePlate(pitch_mm, hole_diameter_mm, thickness_mm, rows, cols, material=ALUMINIUM,
  margin_mm=None, present=None, hole_diameters_mm=None)``: plate centred at the origin, faces
  at ``z = ±thickness/2``, holes parallel to z, hole (i, j) at ``x = (j - (cols-1)/2) pitch``,
  ``y = (i - (rows-1)/2) pitch``; ``present`` (rows, cols) bool leaves holes out,
  ``hole_diameters_mm`` (rows, cols) sets each hole's diameter (a marker);
  ``.hole_centres(only_present=False)`` -> (K, 3) on z = 0, row-major.
- dust: ``Dust(centres (D, 3), diameters_mm, material=STEEL, shape="sphere"|"disc")``,
  ``random_dust(plate, n, seed, diameter_mm=(0.2, 1.0), face=-1, accept=None)`` (on the metal,
  lying on a face), ``Assembly([plate, dust])`` images disjoint parts of several materials.
- every phantom: ``.path_lengths(origin (3,), directions (N, 3) unit) -> (N,)`` mm of material,
  ``.contains(points (N, 3)) -> (N,) bool``, ``.bounds``.
- ``render(model, phantom, pose, image_size=(768, 572), *, detector=Detector(), spectrum=None,
  energy_kev=None, seed=None, noise=True, supersample=1) -> (height, width) uint8``
  (``detector.bits=16``: uint16). Holes and voids are brighter than metal. ``noise=False``:
  the expected image; ``detector=Detector.ideal()``: exactly ``65535 * transmission`` (no
  blur, no field of view).
  ``supersample=s``: s x s beams per pixel, their transmissions averaged.
- ``transmission_image(model, phantom, pose, image_size, *, spectrum/energy_kev,
  supersample=1)`` -> float in (0, 1]; ``path_length_image(model, phantom, pose, image_size,
  *, supersample=1)`` -> mm (all materials).
- physics: ``Material``, ``ALUMINIUM``, ``STEEL``, ``Spectrum.monochromatic(keV)``,
  ``Spectrum.kramers(kvp, filtration=[(material, mm), ...])``, ``transmission(L, material,
  spectrum)``, ``mixed_transmission([(material, L), ...], spectrum)``.
- ``Wheel()``: 5-spoke aluminium wheel, axis z (defaults frame like C0001 under its poses).
- flaws: ``Void(centre, size_mm, rotation)``, ``FlawedPhantom(part, voids)`` (refuses voids
  outside the metal), ``gas_pore``, ``shrinkage_cluster``, ``Flaw`` (id + voids, ``.box``),
  ``random_flaws(part, n, rng, model=, poses=)``.
- sequences: ``rotation_poses(n, step_deg)``, ``simulate_wheel_sequence(out_dir, *,
  n_frames=12, step_deg=5.0, n_flaws=6, seed=0, model=HyperbolicModel.c0001(), ...)`` and
  ``simulate_sequence(out_dir, part, poses, ...)`` write GDXray's layout + ``flaws.json``;
  ``wheel_flaws(wheel, poses, n_flaws=6, seed=0, ...)`` gives the former's flaws unrendered;
  ``superimpose_flaws(series, out_dir, n_flaws=5, seed=0, ...)`` adds flaws to a real series.
"""

from .detector import Detector, detect
from .dust import Assembly, Dust, random_dust
from .flaws import FlawedPhantom, Void, gas_pore, shrinkage_cluster
from .phantom import Block, Phantom
from .physics import (
    ALUMINIUM,
    BERYLLIUM,
    COPPER,
    STEEL,
    TUNGSTEN,
    Material,
    Spectrum,
    mixed_transmission,
    transmission,
)
from .placement import Flaw, random_flaws, truth_boxes
from .plate import HolePlate
from .render import (
    check_pose,
    default_spectrum,
    path_length_image,
    render,
    transmission_image,
)
from .sequence import (
    SimulatedSeries,
    rotation_poses,
    simulate_sequence,
    simulate_wheel_sequence,
    wheel_flaws,
)
from .superimpose import AnnulusRegion, superimpose_flaws
from .wheel import Wheel

__all__ = [
    "ALUMINIUM", "AnnulusRegion", "Assembly", "BERYLLIUM", "Block", "COPPER", "Detector", "Dust",
    "Flaw", "FlawedPhantom", "HolePlate", "Material", "Phantom", "STEEL", "SimulatedSeries",
    "Spectrum", "TUNGSTEN", "Void", "Wheel", "check_pose", "default_spectrum", "detect",
    "gas_pore", "mixed_transmission", "path_length_image", "random_dust", "random_flaws",
    "render", "rotation_poses", "shrinkage_cluster", "simulate_sequence",
    "simulate_wheel_sequence", "superimpose_flaws", "transmission", "transmission_image",
    "truth_boxes", "wheel_flaws",
]

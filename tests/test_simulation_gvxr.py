"""Cross-check against an independent simulator, gVirtualXray (optional: ``pip install gvxr``).

A 60 x 40 x 20 mm aluminium box with a spherical void (radius 8 mm), a point source, a flat
detector 1000 mm away: gVirtualXray rasterises triangle meshes on the GPU (headless EGL, Mesa)
with its own attenuation tables; epiray intersects the exact solids under the same linear
model. The per-pixel attenuation ``-log(I / I0)`` must agree within 1 %.

gvxr runs in a subprocess so that an OpenGL failure cannot take the test session down.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.ndimage

from epiray import LinearModel, Pose
from epiray.simulation import Block, FlawedPhantom, Material, Void, path_length_image

pytestmark = pytest.mark.skipif(importlib.util.find_spec("gvxrPython3") is None,
                                reason="gvxr is not installed (pip install gvxr; see .ci/gvxr.sh)")

WIDTH, HEIGHT, ENERGY_KEV = 200, 160, 60.0

GVXR_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from gvxrPython3 import gvxr

    gvxr.createWindow(-1, 0, "EGL")
    gvxr.setSourcePosition(0.0, 0.0, 0.0, "mm")
    gvxr.usePointSource()
    gvxr.setMonoChromatic({energy}, "keV", 1000)
    gvxr.setDetectorPosition(0.0, 0.0, 1000.0, "mm")
    gvxr.setDetectorUpVector(0, -1, 0)
    gvxr.setDetectorNumberOfPixels({width}, {height})
    gvxr.setDetectorPixelSize(1.0, 1.0, "mm")
    gvxr.makeCuboid("box", 60.0, 40.0, 20.0, "mm")
    gvxr.translateNode("box", 20.0, 0.0, 500.0, "mm")
    gvxr.makeSphere("void", 200, 200, 8.0, "mm")
    gvxr.translateNode("void", 25.0, 5.0, 500.0, "mm")
    gvxr.addPolygonMeshAsOuterSurface("box")
    gvxr.setElement("box", "Al")
    gvxr.addPolygonMeshAsInnerSurface("void")
    gvxr.setElement("void", "N")
    gvxr.setDensity("void", 1e-9, "g/cm3")
    image = np.array(gvxr.computeXRayImage(), dtype=float)
    white = np.array(gvxr.getWhiteImage(), dtype=float)
    np.save(sys.argv[1], -np.log(image / white))
    np.save(sys.argv[2], np.array([gvxr.getDensity("box")]))
""")


def test_box_with_spherical_void_agrees_with_gvxr(tmp_path):
    script = tmp_path / "render_gvxr.py"
    script.write_text(GVXR_SCRIPT.format(energy=ENERGY_KEV, width=WIDTH, height=HEIGHT))
    out, density_file = tmp_path / "mu_l.npy", tmp_path / "density.npy"
    run = subprocess.run([sys.executable, str(script), str(out), str(density_file)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and out.exists(), f"gvxr failed:\n{run.stderr[-2000:]}"
    gvxr_attenuation = np.load(out)
    density = float(np.load(density_file)[0])  # gvxr's density of aluminium (2.698 g/cm3)

    # gvxr's detector: column = 99.5 + x, row = 79.5 - y (mm on the detector, 1 mm pixels)
    model = LinearModel(1000.0, np.array([[1.0, 0.0, (WIDTH - 1) / 2],
                                          [0.0, -1.0, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]]))
    phantom = FlawedPhantom(Block((60.0, 40.0, 20.0)), [Void([5.0, 5.0, 0.0], [16.0] * 3)])
    pose = Pose.from_manipulator(20.0, 0.0, 500.0, 0.0, 0.0, 0.0)
    mu = float(Material("aluminium", "Al", density).mu(ENERGY_KEV)[0])
    ours = mu * path_length_image(model, phantom, pose, (WIDTH, HEIGHT))

    # compare away from the box's silhouette (2 px), where a pixel-centre ray grazes a face
    inside = scipy.ndimage.binary_erosion(ours > 0, iterations=2)
    void = inside & (ours < mu * 19.9)
    assert inside.sum() > 8000 and void.sum() > 500
    relative = np.abs(gvxr_attenuation - ours)[inside] / ours[inside]
    assert relative.max() < 0.01
    assert np.median(relative) < 1e-3
    outside = ~scipy.ndimage.binary_dilation(ours > 0, iterations=2)
    assert np.abs(gvxr_attenuation[outside]).max() < 1e-4  # float32 round-off in gvxr

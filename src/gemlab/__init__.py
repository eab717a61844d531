"""gemlab: Kishino's granular element method for 2D disc assemblies, with a DEM reference.

The API in three calls (see README.md):

    scene = gemlab.load_scene("scenes/isotropic_paper.toml")
    gemlab.run(scene, "iso.h5")
    rf = gemlab.open_run("iso.h5")      # rf.steps: pandas, one row per step; rf.step(k): arrays
"""
from gemlab.api import load_scene, make_solver, open_run, run

__all__ = ["load_scene", "run", "open_run", "make_solver"]

"""vmatch engine: the vision library (no web code), one domain package per idea.

Layers, bottom to top (a package imports only from packages below it; checked by
``tests/engine/test_layering.py``):

  core        camera maths, meshes, images, errors, spherical harmonics (the conventions)
  templates   the built-in vehicle templates and user templates from mesh files
  render      headless EGL renderer on one dedicated GL thread (G-buffers)
  handover    Jelaca et al.: projection-profile signatures, gating, Hungarian assignment
  pose        Hou et al. model determination and 6-DOF pose from image edges
  photometry  Hou et al. albedo, SH lighting, per-texel albedo, relighting and NMD
  matching    the fit pipeline (pose + photometry) and comparing fits
  sim         synthetic images, galleries and tunnels from our own templates
  evaluation  the papers' experiments and their reports

docs/ARCHITECTURE.md draws each paper's data flow through these packages.
"""

__version__ = "0.1.0"

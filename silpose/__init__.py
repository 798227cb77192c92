"""silpose: 3D human pose from image silhouettes with Taichi kernels.

The distribution installs three subpackages: ``silpose.kernels`` (Taichi
primitives), ``silpose.engine`` (model, camera, likelihood, fitting) and
``silpose.tracking`` (sources, tracker, MCAP logs, CLI).
"""

__version__ = "0.1.0"

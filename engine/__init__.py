"""Model, camera, silhouettes, likelihood and fitting, composed from silpose.kernels."""

"""Confidence-augmented pseudo-LiDAR clouds (paper Sec. III-A, III-D): disparity -> points with confidence,
foreground + ground-plane filtering (:mod:`.build`), the numba kernels (:mod:`.kernels`), the cloud
measurements (:mod:`.metrics`)."""

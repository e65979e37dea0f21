"""CG-Stereo pipeline library: plain, typed functions and modules used by the DVC stages.

Nothing in this package reads configuration files: every function takes explicit arguments.

numba's on-disk cache (``cache=True`` kernels) would otherwise be written next to the sources, inside
the folders that DVC hashes as stage dependencies, so every machine would record other hashes. It goes
to ``.cache/numba`` beside the package (git- and dvc-ignored) unless ``NUMBA_CACHE_DIR`` is set.
"""

import os
import sys
from pathlib import Path

__version__ = "0.1.0"

NUMBA_CACHE_DIR = os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".cache" / "numba"))
if "numba" in sys.modules:  # numba read its config before this package: point its cache there too
    sys.modules["numba"].config.CACHE_DIR = NUMBA_CACHE_DIR

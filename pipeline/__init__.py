"""CG-Stereo pipeline library: plain, typed functions and modules used by the DVC stages.

Nothing in this package reads configuration files: every function takes explicit arguments.
"""

__version__ = "0.1.0"

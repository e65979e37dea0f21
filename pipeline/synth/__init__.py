"""Synthetic KITTI-format world: street scenes ray-cast into a stereo pair and a 64-beam LiDAR.

Public API::

    SynthConfig                                  every knob, with defaults (config.py)
    render_frame(config, index) -> SynthFrame    one frame, deterministic in (seed, index), no I/O
    synthesize(root, config, workers, progress)  write a KITTI object root, returns summary stats
    difficulty(labels, scale)                    KITTI easy/moderate/hard of label rows

Modules: config, primitives (shapes + intersections), raycast (camera and grid casting), textures,
camera (rig + renderer), lidar, shapes (object models), scene (street + object placement),
background (clutter), labels, frame, writer.
"""

from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import SynthFrame, render_frame
from pipeline.synth.labels import difficulty
from pipeline.synth.writer import synthesize

__all__ = ["SynthConfig", "SynthFrame", "difficulty", "render_frame", "synthesize"]

"""Synthetic KITTI-format world: street scenes ray-cast into a stereo pair and a 64-beam LiDAR.

Public API (import from the modules, so that a stage importing one of them -- e.g. the params schema
importing ``config`` -- does not run, and so depend on, the whole renderer)::

    config.SynthConfig                                  every knob, with defaults
    frame.render_frame(config, index) -> SynthFrame     one frame, deterministic in (seed, index), no I/O
    writer.synthesize(root, config, workers, progress)  write a KITTI object root, returns summary stats
    labels.difficulty(labels, scale)                    KITTI easy/moderate/hard of label rows

Modules: config, primitives (shapes + intersections), raycast (camera and grid casting), textures,
camera (rig + renderer), lidar, shapes (object models), scene (street + object placement),
background (clutter), labels, frame, writer.
"""

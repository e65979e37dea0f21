# @package _global_
# The ped_cyc study's detector schedule at profile=cpu_small, chosen by conf/config.yaml's
# `study_profile: ${study}_${profile}` (so profile=paper keeps its own schedule). Twice the car's RCNN epochs
# (2800 steps): on the LiDAR bound with oracle masks, Pedestrian AP3D@0.5 R40 moderate 46.9 +/- 1.6 (two seeds,
# 28 epochs) -> 60.8, Cyclist 85.3 +/- 1.8 -> 84.5; the pedestrian box length was what lacked training
# (docs/experiments/pedestrians-cyclists.md). It adds about 12 minutes to the group's detector training.
profile:
  detector:
    rcnn:
      epochs: 56

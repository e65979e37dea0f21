# @package _global_
# The ped_cyc study's detector schedule at profile=cpu_small, chosen by conf/config.yaml's
# `study_profile: ${study}_${profile}` (so profile=paper keeps its own schedule). 44 RCNN epochs (2200 steps)
# against the car's 28: on the LiDAR bound with oracle masks, Pedestrian AP3D@0.5 R40 moderate 46.9 +/- 1.6
# (28 epochs, two seeds) -> 61.1 (44, one seed) and 60.6 +/- 0.3 (56, two seeds), Cyclist 85.3 +/- 1.8 -> 86.6
# and 85.6 +/- 1.5; the pedestrian box length was what lacked training, and 44 epochs keep the group's row
# inside its 60-minute budget (docs/experiments/pedestrians-cyclists.md). About 7 minutes more than the car's
# schedule on the group's detector training.
profile:
  detector:
    rcnn:
      epochs: 44

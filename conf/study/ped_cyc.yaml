# @package _global_
# The paper's Table III: the pedestrian and cyclist group alone (one stereo network and one detector for
# it, as the paper trains), on synthetic data with more of them, so the val split holds at least 400
# moderate pedestrians and 250 moderate cyclists (measured on the default val frames: 561 and 365; the
# default data hold 336 and 158, where AP moves by whole points from one box). The four rows of Table III:
#   dvc exp run --queue -n pedcyc-<source> -S study=ped_cyc -S clouds=<lidar|depth|stereo|sgbm>
# On KITTI (data=kitti) the synth keys are unused and only the class group and the input sampling change.
# The group's detector samples up to half of its input points from the foreground first: pedestrians at
# 20-40 m keep their few points (on the LiDAR bound, Pedestrian AP3D@0.5 34.3 -> 45.8, Cyclist 74.2 -> 84.0;
# docs/experiments/pedestrians-cyclists.md). At profile=cpu_small its RCNN also trains 44 epochs (the car's 28)
# (conf/study_profile/ped_cyc_cpu_small.yaml; profile=paper keeps its schedule).
profile:
  stereo_groups: [ped_cyc]
data:
  synth:
    pedestrians_min: 2
    pedestrians_max: 8
    cyclists_min: 1
    cyclists_max: 5
detector:
  foreground_share: 0.5

# Clouds from the real LiDAR scans (same filtering as stereo clouds): the detector's upper-bound run.
defaults:
  - stereo
  - _self_
source: lidar

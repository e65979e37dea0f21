# Clouds from the completed ground-truth depth (depth_gt's IP-Basic depth as disparity, confidence 1):
# a perfect stereo network with the same test-time masks and ground points, so the detector's own share
# of the gap to the LiDAR upper bound.
defaults:
  - stereo
  - _self_
source: depth

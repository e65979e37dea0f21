# Clouds from OpenCV's StereoSGBM (stage sgbm, the settings of stereo_eval.sgbm): what a user gets with
# no stereo training at all, through the same detector recipe.
defaults:
  - stereo
  - _self_
source: sgbm

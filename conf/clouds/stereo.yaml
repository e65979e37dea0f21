# Pseudo-LiDAR clouds (stage clouds): disparity -> points by Eq. 1 with each frame's P2 and P2/P3
# baseline, 4th channel the stereo confidence; foreground points of the group's classes plus the points
# within ground_tau of a per-frame RANSAC ground plane (3DOP). See pipeline/clouds/build.py.
source: stereo              # stereo (the network) | lidar (the scans: the upper bound) | depth (completed GT depth) | sgbm
lidar_channel: one          # source=lidar: 4th channel 1 (one) or the reflectance
depth_noise: none           # source=depth, the depth-error budget: none | pixel (Gaussian per pixel) | object (one per instance)
depth_noise_px: 0.0         # px; standard deviation of that noise in disparity
min_confidence: 0.0         # disparity sources, an option (not the paper's): foreground pixels below it give no point
instance_fit: none          # disparity sources, an option beyond the paper: none | plane (robust plane per instance)
instance_fit_min_pixels: 20 # instances with fewer valid pixels keep their disparity
min_disparity: 1.0          # px; smaller disparities give no point (no division by zero)
max_depth: 80.0             # m; no points farther away (no points at infinity)
x_range: [-40.0, 40.0]      # PointRCNN's area scope, rect frame, metres
y_range: [-1.0, 3.0]
z_range: [0.0, 70.4]
ground_tau: 0.2             # m; background points this close to the plane are kept as ground
camera_height: 1.65         # m; the nominal plane (0, -1, 0, h): horizon, prior and fallback
region: auto                # auto (road class if the masks have one, else below_horizon) | road | below_horizon
horizon_margin_px: 0.0      # px; the below-horizon region starts this far under the nominal horizon row
prior_band: 0.6             # m; RANSAC candidates lie within this distance of the nominal plane
fit_max_depth: 40.0         # m; RANSAC candidates at most this deep (stereo depth noise grows with z^2)
max_fit_points: 4000        # candidates subsampled evenly to at most this many
ransac_threshold: 0.1       # m; inlier distance
ransac_iterations: 100
min_inliers: 100            # fewer inliers: fall back to the nominal plane (counted)
max_tilt_deg: 10.0          # a fitted normal tilted more than this from the nominal one: fall back

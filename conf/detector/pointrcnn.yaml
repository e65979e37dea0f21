# PointRCNN on the confidence-augmented pseudo-LiDAR clouds.
name: pointrcnn
use_confidence: true

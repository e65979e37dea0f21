"""PointRCNN on pseudo-LiDAR clouds (paper Sec. III-E): config, data, networks, losses, proposals, model files."""

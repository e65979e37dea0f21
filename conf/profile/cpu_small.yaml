# Sized for the embedded synthetic data on 2 CPU cores: the whole pipeline in minutes.
name: cpu_small
workers: 2
shard_mb: 256
stereo_groups: [car]

# The paper's schedule (Li, Ku, Waslander 2020, Sec. IV) on real KITTI with GPUs.
name: paper
workers: 8
shard_mb: 512
stereo_groups: [car, ped_cyc]

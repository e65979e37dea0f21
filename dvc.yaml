# The CG-Stereo stage graph. Every path comes from params.yaml (${paths.*}, ${data.root}); each stage
# declares only the params it reads, so an override re-runs exactly the stages that depend on it.
stages:
  synthesize:
    cmd: python -m stages.synthesize
    deps:
      - pipeline/synth
      - stages/synthesize.py
    params:
      - data.name
      - data.synth
    outs:
      - ${paths.synthetic_root}

  ingest:
    cmd: python -m stages.ingest
    deps:
      - ${data.root}
      - pipeline/kitti
      - pipeline/store.py
      - stages/ingest.py
    params:
      - data.splits
      - profile.shard_mb
    outs:
      - ${paths.frames}

  depth_gt:
    cmd: python -m stages.depth_gt
    deps:
      - ${paths.frames}
      - pipeline/depth
      - stages/depth_gt.py
    params:
      - depth_gt
    outs:
      - ${paths.depth_gt}
    metrics:
      - ${paths.metrics_dir}/depth_gt.json:
          cache: false

  mask_gt:
    cmd: python -m stages.mask_gt
    deps:
      - ${paths.frames}
      - ${paths.depth_gt}
      - pipeline/masks/gt.py
      - stages/mask_gt.py
    params:
      - mask_gt
    outs:
      - ${paths.masks_gt}
    metrics:
      - ${paths.metrics_dir}/masks_gt.json:
          cache: false

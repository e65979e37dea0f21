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
      - profile.shard_mb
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
      - profile.shard_mb
    outs:
      - ${paths.masks_gt}
    metrics:
      - ${paths.metrics_dir}/masks_gt.json:
          cache: false

  train_stereo:
    foreach: ${profile.stereo_groups}
    do:
      cmd: python -m stages.train_stereo --group ${item}
      deps:
        - ${paths.frames}
        - ${paths.depth_gt}
        - ${paths.masks_gt}
        - pipeline/stereo
        - pipeline/train
        - stages/train_stereo.py
      params:
        - seed
        - stereo
        - profile.stereo
        - class_groups.${item}
        - stereo_eval.far_depth
      outs:
        - ${paths.stereo_models}/${item}.pt
      metrics:
        - ${paths.logs_dir}/stereo_${item}/metrics.json:
            cache: false
            persist: true
      plots:
        - ${paths.logs_dir}/stereo_${item}/plots/metrics:
            cache: false
            persist: true
            x: step

  infer_stereo:
    cmd: python -m stages.infer_stereo
    deps:
      - ${paths.frames}
      - ${paths.depth_gt}
      - ${paths.masks_gt}
      - ${masks.store}
      - ${paths.stereo_models}
      - pipeline/stereo
      - pipeline/eval/stereo.py
      - pipeline/eval/depth.py
      - stages/infer_stereo.py
    params:
      - masks
      - profile.stereo_groups
      - profile.shard_mb
      - class_groups
      - stereo_eval
    outs:
      - ${paths.disparity_dir}
    metrics:
      - ${paths.metrics_dir}/stereo.json:
          cache: false
    plots:
      - ${paths.plots_dir}/stereo:
          cache: false
          x: confidence_lo
          y: error_median

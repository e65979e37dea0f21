# The CG-Stereo stage graph. Every path comes from params.yaml (${paths.*}, ${data.root}); each stage
# declares only the params it reads, so an override re-runs exactly the stages that depend on it.
# No output is `persist: true`: DVC keeps no run-cache entry for a stage with one, and the training
# stages' entries are what lets an experiment (or a seed) whose training params an earlier run had
# restore that run's model instead of training it again. A killed training resumes from its
# checkpoints (paths.checkpoints_dir, never a declared output) with the same weights, and writes back
# the dvclive history each checkpoint keeps (DVC removes a stage's outputs before it runs it).
#
# A stage's deps: its data inputs first (written by hand, quoted), then the project modules its command
# imports, one package per line. Those are generated from the import closure, never edited by hand:
#
#     python -m tests.stage_deps --write    # after any change to what a stage imports
#
# (tests/test_stage_deps.py fails while they are stale: a missing module would leave a stage "up to
# date" after an edit to it, an extra one would re-run it for edits it never sees).
stages:
  synthesize:
    cmd: python -m stages.synthesize
    deps: [
      pipeline/__init__.py, pipeline/classes.py, pipeline/progress.py, pipeline/store.py,
      pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
      pipeline/geometry/frames.py,
      pipeline/kitti/__init__.py, pipeline/kitti/calib.py, pipeline/kitti/errors.py, pipeline/kitti/images.py,
      pipeline/kitti/labels.py, pipeline/kitti/layout.py, pipeline/kitti/planes.py, pipeline/kitti/velodyne.py,
      pipeline/synth,
      stages/__init__.py, stages/config.py, stages/synthesize.py]
    params:
      - data.name
      - data.synth
    outs:
      - ${paths.synthetic_root}

  ingest:
    cmd: python -m stages.ingest
    deps: ["${data.root}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/parallel.py, pipeline/progress.py, pipeline/store.py,
      pipeline/geometry/__init__.py, pipeline/geometry/calibration.py, pipeline/geometry/frames.py,
      pipeline/kitti/__init__.py, pipeline/kitti/calib.py, pipeline/kitti/errors.py, pipeline/kitti/frame.py,
      pipeline/kitti/images.py, pipeline/kitti/ingest.py, pipeline/kitti/labels.py, pipeline/kitti/layout.py,
      pipeline/kitti/planes.py, pipeline/kitti/velodyne.py,
      stages/__init__.py, stages/config.py, stages/ingest.py]
    params:
      - data.splits
      - profile.shard_mb
    outs:
      - ${paths.frames}

  depth_gt:
    cmd: python -m stages.depth_gt
    deps: ["${paths.frames}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/jsonio.py, pipeline/parallel.py,
      pipeline/progress.py, pipeline/store.py,
      pipeline/depth/__init__.py, pipeline/depth/completion.py, pipeline/depth/disparity.py,
      pipeline/depth/ground_truth.py, pipeline/depth/ip_basic.py, pipeline/depth/kernels.py,
      pipeline/depth/projection.py,
      pipeline/geometry/__init__.py, pipeline/geometry/calibration.py, pipeline/geometry/frames.py,
      stages/__init__.py, stages/config.py, stages/depth_gt.py]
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
    deps: ["${paths.frames}", "${paths.depth_gt}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/jsonio.py, pipeline/parallel.py,
      pipeline/progress.py, pipeline/store.py,
      pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
      pipeline/geometry/frames.py,
      pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
      pipeline/masks/__init__.py, pipeline/masks/gt.py,
      stages/__init__.py, stages/config.py, stages/mask_gt.py]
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
      deps: ["${paths.frames}", "${paths.depth_gt}", "${paths.masks_gt}",
        pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/parallel.py, pipeline/progress.py,
        pipeline/store.py,
        pipeline/eval/__init__.py, pipeline/eval/depth.py, pipeline/eval/stereo.py,
        pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
        pipeline/geometry/frames.py,
        pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
        pipeline/masks/__init__.py, pipeline/masks/gt.py,
        pipeline/stereo/__init__.py, pipeline/stereo/backbone.py, pipeline/stereo/checkpoint.py,
        pipeline/stereo/config.py, pipeline/stereo/correlation.py, pipeline/stereo/decoder.py,
        pipeline/stereo/density.py, pipeline/stereo/images.py, pipeline/stereo/inference.py, pipeline/stereo/losses.py,
        pipeline/stereo/model.py, pipeline/stereo/persist.py, pipeline/stereo/training.py,
        pipeline/stereo/training_data.py,
        pipeline/train,
        stages/__init__.py, stages/config.py, stages/train_stereo.py]
      params:
        - seed
        - stereo
        - profile.stereo
        - class_groups.${item}
        - stereo_eval.far_depth
        - stereo_eval.d1_abs_px
        - stereo_eval.d1_rel
      outs:
        - ${paths.stereo_models}/${item}.pt
      metrics:
        - ${paths.logs_dir}/stereo_${item}/metrics.json:
            cache: false
      plots:
        - ${paths.logs_dir}/stereo_${item}/plots/metrics:
            cache: false
            x: step

  infer_stereo_shard:
    foreach: ${fanout.shards}
    do:
      cmd: python -m stages.infer_stereo --shard ${item}
      deps: ["${paths.frames}", "${masks.store}", "${paths.stereo_models}",
        pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/jsonio.py, pipeline/parallel.py,
        pipeline/progress.py, pipeline/shards.py, pipeline/store.py,
        pipeline/eval/__init__.py, pipeline/eval/depth.py, pipeline/eval/stereo.py, pipeline/eval/stereo_baselines.py,
        pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
        pipeline/geometry/frames.py,
        pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
        pipeline/masks/__init__.py, pipeline/masks/gt.py,
        pipeline/stereo,
        pipeline/train,
        stages/__init__.py, stages/config.py, stages/fanout.py, stages/infer_stereo.py]
      params:
        - fanout
        - masks
        - profile.stereo_groups
        - profile.shard_mb
        - profile.stereo.device
        - class_groups
      outs:
        - ${paths.disparity_dir}_shards/${item}

  infer_stereo:
    cmd: python -m stages.infer_stereo --merge
    deps: ["${paths.frames}", "${paths.depth_gt}", "${paths.masks_gt}", "${masks.store}",
      "${paths.disparity_dir}_shards",
      pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/jsonio.py, pipeline/parallel.py,
      pipeline/progress.py, pipeline/shards.py, pipeline/store.py,
      pipeline/eval/__init__.py, pipeline/eval/depth.py, pipeline/eval/stereo.py, pipeline/eval/stereo_baselines.py,
      pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
      pipeline/geometry/frames.py,
      pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
      pipeline/masks/__init__.py, pipeline/masks/gt.py,
      pipeline/stereo,
      pipeline/train,
      stages/__init__.py, stages/config.py, stages/fanout.py, stages/infer_stereo.py]
    params:
      - fanout
      - masks
      - profile.stereo_groups
      - profile.shard_mb
      - profile.stereo.device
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

  sgbm:
    cmd: python -m stages.sgbm
    deps: ["${paths.frames}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/parallel.py, pipeline/progress.py,
      pipeline/store.py,
      pipeline/eval/__init__.py, pipeline/eval/sgbm_store.py, pipeline/eval/stereo_baselines.py,
      stages/__init__.py, stages/config.py, stages/sgbm.py]
    params:
      - stereo_eval.sgbm
      - profile.workers
      - profile.shard_mb
    outs:
      - ${paths.disparity_dir}_sgbm.zarr

  train_seg:
    cmd: python -m stages.train_seg
    deps: ["${paths.frames}", "${paths.masks_gt}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/progress.py, pipeline/store.py,
      pipeline/masks/__init__.py, pipeline/masks/segment.py, pipeline/masks/segnet.py,
      pipeline/train,
      stages/__init__.py, stages/config.py, stages/train_seg.py]
    params:
      - seed
      - profile.seg
    outs:
      - ${paths.seg_model}
    metrics:
      - ${paths.logs_dir}/seg/metrics.json:
          cache: false
    plots:
      - ${paths.logs_dir}/seg/plots/metrics:
          cache: false
          x: step

  segment:
    foreach: ${masks.run_segment}
    do:
      cmd: python -m stages.segment
      deps: ["${paths.frames}", "${paths.masks_gt}", "${paths.seg_model}",
        pipeline/__init__.py, pipeline/classes.py, pipeline/jsonio.py, pipeline/progress.py, pipeline/store.py,
        pipeline/masks/__init__.py, pipeline/masks/segment.py, pipeline/masks/segnet.py,
        pipeline/train,
        stages/__init__.py, stages/config.py, stages/segment.py]
      params:
        - masks.name
        - segment
        - profile.seg.device
        - profile.shard_mb
        - class_groups
      outs:
        - ${masks.store}
      metrics:
        - ${paths.metrics_dir}/segmentation.json:
            cache: false

  masks_external:
    foreach: ${masks.run_external}
    do:
      cmd: python -m stages.masks_external
      deps: ["${masks.external_dir}", "${paths.frames}",
        pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/parallel.py, pipeline/progress.py,
        pipeline/store.py,
        pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/images.py, pipeline/kitti/labels.py,
        pipeline/masks/__init__.py, pipeline/masks/external.py,
        stages/__init__.py, stages/config.py, stages/masks_external.py]
      params:
        - masks.name
        - masks.external_dir
        - masks.rider_dilation
        - masks.min_area
        - masks.class_map
        - profile.workers
        - profile.shard_mb
      outs:
        - ${masks.store}

  clouds_shard:
    foreach: ${fanout.shards}
    do:
      cmd: python -m stages.clouds --shard ${item}
      deps: ["${paths.frames}", "${masks.store}", "${paths.disparity_dir}", "${paths.depth_gt}",
        "${paths.disparity_dir}_sgbm.zarr",
        pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/jsonio.py, pipeline/parallel.py,
        pipeline/progress.py, pipeline/shards.py, pipeline/store.py,
        pipeline/clouds,
        pipeline/eval/__init__.py, pipeline/eval/kitti.py, pipeline/eval/kitti_match.py, pipeline/eval/sgbm_store.py,
        pipeline/eval/stereo_baselines.py,
        pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
        pipeline/geometry/frames.py, pipeline/geometry/iou.py, pipeline/geometry/planes.py,
        pipeline/kitti/__init__.py, pipeline/kitti/calib.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
        pipeline/kitti/layout.py,
        stages/__init__.py, stages/clouds.py, stages/config.py, stages/fanout.py]
      params:
        - seed
        - fanout
        - clouds
        - masks.name
        - profile.stereo_groups
        - profile.workers
        - profile.shard_mb
        - class_groups
      outs:
        - ${paths.clouds_dir}_shards/${item}

  clouds:
    cmd: python -m stages.clouds --merge
    deps: ["${paths.frames}", "${masks.store}", "${paths.disparity_dir}", "${paths.depth_gt}",
      "${paths.disparity_dir}_sgbm.zarr", "${paths.clouds_dir}_shards",
      pipeline/__init__.py, pipeline/classes.py, pipeline/framewise.py, pipeline/jsonio.py, pipeline/parallel.py,
      pipeline/progress.py, pipeline/shards.py, pipeline/store.py,
      pipeline/clouds,
      pipeline/eval/__init__.py, pipeline/eval/kitti.py, pipeline/eval/kitti_match.py, pipeline/eval/sgbm_store.py,
      pipeline/eval/stereo_baselines.py,
      pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
      pipeline/geometry/frames.py, pipeline/geometry/iou.py, pipeline/geometry/planes.py,
      pipeline/kitti/__init__.py, pipeline/kitti/calib.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
      pipeline/kitti/layout.py,
      stages/__init__.py, stages/clouds.py, stages/config.py, stages/fanout.py]
    params:
      - fanout
      - clouds
      - masks.name
      - profile.stereo_groups
      - profile.shard_mb
      - class_groups
    outs:
      - ${paths.clouds_dir}
    metrics:
      - ${paths.metrics_dir}/clouds.json:
          cache: false

  export_clouds:
    cmd: python -m stages.export_clouds
    deps: ["${paths.clouds_dir}", "${paths.frames}", "${data.root}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/progress.py, pipeline/store.py,
      pipeline/geometry/__init__.py, pipeline/geometry/calibration.py, pipeline/geometry/frames.py,
      pipeline/kitti/__init__.py, pipeline/kitti/calib.py, pipeline/kitti/errors.py, pipeline/kitti/export.py,
      pipeline/kitti/layout.py, pipeline/kitti/planes.py, pipeline/kitti/velodyne.py,
      stages/__init__.py, stages/config.py, stages/export_clouds.py]
    params:
      - export_clouds
      - profile.stereo_groups
    outs:
      - ${paths.export_dir}

  train_detector:
    foreach: ${profile.stereo_groups}
    do:
      cmd: python -m stages.train_detector --group ${item}
      deps: ["${paths.clouds_dir}/${item}.zarr", "${paths.frames}",
        pipeline/__init__.py, pipeline/classes.py, pipeline/progress.py, pipeline/store.py,
        pipeline/detector/__init__.py, pipeline/detector/coder.py, pipeline/detector/config.py,
        pipeline/detector/data.py, pipeline/detector/losses.py, pipeline/detector/model.py,
        pipeline/detector/network.py, pipeline/detector/ops.py, pipeline/detector/proposals.py,
        pipeline/detector/roi.py, pipeline/detector/schedule.py, pipeline/detector/targets.py,
        pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
        pipeline/geometry/frames.py, pipeline/geometry/iou.py,
        pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
        pipeline/train,
        stages/__init__.py, stages/config.py, stages/detector_common.py, stages/train_detector.py]
      params:
        - seed
        - detector
        - profile.detector
        - class_groups.${item}
      outs:
        - ${paths.detector_models}/${item}.pt
      metrics:
        - ${paths.logs_dir}/detector_${item}_rcnn/metrics.json:
            cache: false
      plots:
        - ${paths.logs_dir}/detector_${item}_rpn/plots/metrics:
            cache: false
            x: step
        - ${paths.logs_dir}/detector_${item}_rcnn/plots/metrics:
            cache: false
            x: step

  detect_shard:
    matrix:
      group: ${profile.stereo_groups}
      shard: ${fanout.shards}
    cmd: python -m stages.detect --group ${item.group} --shard ${item.shard}
    deps: ["${paths.clouds_dir}/${item.group}.zarr", "${paths.frames}", "${paths.detector_models}/${item.group}.pt",
      pipeline/__init__.py, pipeline/classes.py, pipeline/jsonio.py, pipeline/progress.py, pipeline/shards.py,
      pipeline/store.py,
      pipeline/detector/__init__.py, pipeline/detector/coder.py, pipeline/detector/config.py,
      pipeline/detector/data.py, pipeline/detector/diagnostics.py, pipeline/detector/losses.py,
      pipeline/detector/merge.py, pipeline/detector/model.py, pipeline/detector/network.py, pipeline/detector/ops.py,
      pipeline/detector/proposals.py, pipeline/detector/roi.py, pipeline/detector/run.py, pipeline/detector/targets.py,
      pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
      pipeline/geometry/frames.py, pipeline/geometry/iou.py,
      pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
      pipeline/train,
      stages/__init__.py, stages/config.py, stages/detect.py, stages/detector_common.py, stages/fanout.py]
    params:
      - seed
      - fanout
      - detector                # the whole section, as loaded: a training-only key retrains the model anyway
      - profile.detector.threads
      - class_groups.${item.group}
    outs:
      - ${paths.detections_dir}_shards/${item.group}/${item.shard}

  detect:
    foreach: ${profile.stereo_groups}
    do:
      cmd: python -m stages.detect --group ${item} --merge
      deps: ["${paths.clouds_dir}/${item}.zarr", "${paths.detections_dir}_shards/${item}",
        pipeline/__init__.py, pipeline/classes.py, pipeline/jsonio.py, pipeline/progress.py, pipeline/shards.py,
        pipeline/store.py,
        pipeline/detector/__init__.py, pipeline/detector/coder.py, pipeline/detector/config.py,
        pipeline/detector/data.py, pipeline/detector/diagnostics.py, pipeline/detector/losses.py,
        pipeline/detector/merge.py, pipeline/detector/model.py, pipeline/detector/network.py, pipeline/detector/ops.py,
        pipeline/detector/proposals.py, pipeline/detector/roi.py, pipeline/detector/run.py,
        pipeline/detector/targets.py,
        pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
        pipeline/geometry/frames.py, pipeline/geometry/iou.py,
        pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py,
        pipeline/train,
        stages/__init__.py, stages/config.py, stages/detect.py, stages/detector_common.py, stages/fanout.py]
      params:
        - fanout
        - detector.test_proposals
      outs:
        - ${paths.detections_dir}/${item}.zarr
        - ${paths.detections_dir}/${item}_txt

  evaluate:
    cmd: python -m stages.evaluate
    deps: ["${paths.frames}", "${paths.detections_dir}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/jsonio.py, pipeline/progress.py, pipeline/store.py,
      pipeline/eval/__init__.py, pipeline/eval/kitti.py, pipeline/eval/kitti_match.py,
      pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
      pipeline/geometry/frames.py, pipeline/geometry/iou.py,
      pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py, pipeline/kitti/layout.py,
      pipeline/synth/__init__.py, pipeline/synth/config.py,
      stages/__init__.py, stages/config.py, stages/evaluate.py]
    params:
      - data.name
      - data.synth.scale
      - profile.stereo_groups
      - class_groups
    outs:
      - ${paths.detection_results}
    metrics:
      - ${paths.metrics_dir}/detection.json:
          cache: false
    plots:
      - ${paths.plots_dir}/detection:
          cache: false
          x: recall
          y: 3d_moderate_loose

  submission:
    cmd: python -m stages.submission
    deps: ["${paths.frames}", "${paths.detection_results}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/store.py,
      pipeline/kitti/__init__.py, pipeline/kitti/errors.py, pipeline/kitti/labels.py, pipeline/kitti/submission.py,
      stages/__init__.py, stages/config.py, stages/submission.py]
    params:
      - data.name
      - submission
    outs:
      - ${submission.dir}

  report:
    cmd: python -m stages.report
    deps: ["${paths.metrics_dir}/stereo.json", "${paths.metrics_dir}/detection.json", "${paths.plots_dir}/stereo",
      "${paths.plots_dir}/detection", "${paths.frames}", "${paths.clouds_dir}", "${paths.detections_dir}",
      pipeline/__init__.py, pipeline/classes.py, pipeline/store.py,
      pipeline/geometry/__init__.py, pipeline/geometry/boxes.py, pipeline/geometry/calibration.py,
      pipeline/geometry/frames.py, pipeline/geometry/points.py,
      pipeline/report,
      stages/__init__.py, stages/config.py, stages/report.py]
    params:
      - seed
      - data.name
      - profile.name
      - masks.name
      - stereo.model.split
      - stereo.loss.alpha
      - detector.use_confidence
      - profile.stereo_groups
      - class_groups
      - report
    outs:
      - ${report.dir}:
          cache: false

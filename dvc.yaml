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

"""PointRCNN on the confidence-augmented clouds (paper Sec. III-E): configuration and params schema
(:mod:`.config`), inputs and augmentation (:mod:`.data`), the networks (:mod:`.network`, :mod:`.model`),
and the per-frame detection runner (:mod:`.run`)."""

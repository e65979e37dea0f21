"""The paper's own numbers (Li, Ku, Waslander, IROS 2020), for the rows of CG-Stereo ("Ours") and its
ablations, keyed like the report's table columns. Shown beside ours only where the setting is the paper's
(KITTI data and the ``paper`` profile); Table III's are KITTI *test* results, ours are on val.
"""

from __future__ import annotations

DIFFS = ("easy", "moderate", "hard")

# Table II: car AP3D / APBEV on KITTI val, R11, at 0.7 and 0.5 IoU
TABLE_II = {
    "CG-Stereo (paper)": {
        **{f"AP3D@0.7 {d}": v for d, v in zip(DIFFS, (76.17, 57.82, 54.63))},
        **{f"APBEV@0.7 {d}": v for d, v in zip(DIFFS, (87.31, 68.69, 65.80))},
        **{f"AP3D@0.5 {d}": v for d, v in zip(DIFFS, (90.58, 87.01, 79.76))},
        **{f"APBEV@0.5 {d}": v for d, v in zip(DIFFS, (97.04, 88.58, 80.34))},
    }
}

# Table III: pedestrian and cyclist AP3D / APBEV on KITTI test, R40
TABLE_III = {
    "CG-Stereo (paper, KITTI test)": {
        **{f"Pedestrian AP3D {d}": v for d, v in zip(DIFFS, (33.22, 24.31, 20.95))},
        **{f"Pedestrian APBEV {d}": v for d, v in zip(DIFFS, (39.24, 29.56, 25.87))},
        **{f"Cyclist AP3D {d}": v for d, v in zip(DIFFS, (47.40, 30.89, 27.73))},
        **{f"Cyclist APBEV {d}": v for d, v in zip(DIFFS, (55.33, 36.25, 32.17))},
    }
}

# Table IV: ablation on KITTI val; foreground absRel / SILog, car moderate AP3D / APBEV at 0.7 IoU
TABLE_IV = {
    "HD3 baseline (paper)": {"fg>20m absRel": 0.047, "fg>20m SILog": 0.126, "AP3D@0.7 moderate": 52.48,
                             "APBEV@0.7 moderate": 67.84},
    "+ split depth (paper)": {"fg>20m absRel": 0.033, "fg>20m SILog": 0.112, "AP3D@0.7 moderate": 54.29,
                              "APBEV@0.7 moderate": 69.15},
    "+ L_pc (paper)": {"fg>20m absRel": 0.027, "fg>20m SILog": 0.112, "AP3D@0.7 moderate": 56.56, "APBEV@0.7 moderate": 69.44},
    "+ confidence (paper)": {"AP3D@0.7 moderate": 57.58, "APBEV@0.7 moderate": 71.17},
}  # fmt: skip

# Table V: estimated (VideoProp-LabelRelax) vs labelled masks, car moderate at 0.7 IoU, KITTI val
TABLE_V = {
    "estimated masks (paper)": {"AP3D@0.7 moderate": 57.57, "APBEV@0.7 moderate": 71.16},
    "labelled masks (paper)": {"AP3D@0.7 moderate": 62.93, "APBEV@0.7 moderate": 75.00},
}

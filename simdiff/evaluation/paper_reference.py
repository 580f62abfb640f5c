"""The SimDiff paper's own numbers (HumanML3D, official T2M evaluator), quoted beside ours in the report.

Source: ``shared/paper/simdiff_paper.txt``, Table 1 (tab:table1) and Table 2 (tab:adapter_scale_ablation); see
also FACTS.md section 5. Columns: R-precision top-3, MM-Dist, FID, Diversity, penetration, floating, sliding (mm).
They were measured with the official evaluator on HumanML3D and are comparable with ours only in direction. Its
SimDiff rows (Table 1 and the Table 2 ablation, whose alpha 0.1 row is Table 1's ddim50 row) are the binary-setting
model, fine-tuned on the HumanML3D motions the tracker kept ("Binary Physical Plausibility").
"""
from __future__ import annotations

COLUMNS: tuple[str, ...] = ("r_precision_top3", "mm_dist", "fid", "diversity", "penetration", "floating", "sliding")

#: (method, sampler) -> the seven columns.
TABLE1: dict[tuple[str, str | None], tuple[float, ...]] = {
    ("ground truth", None): (0.746, 2.95, 0.001, 9.51, 0.000, 22.796, 0.206),
    ("backbone", "ddpm1000"): (0.7113, 3.6446, 0.4188, 9.4421, 0.0463, 33.5369, 0.4290),
    ("backbone", "ddim50"): (0.7222, 3.4657, 0.5806, 9.8482, 0.0372, 30.9683, 0.4053),
    ("physdiff", "ddpm1000"): (0.5994, 4.3652, 1.9115, 8.3069, 0.0074, 16.3494, 0.0145),
    ("physdiff", "ddim50"): (0.5678, 4.5681, 3.4114, 8.1195, 0.0009, 15.2162, 0.0082),
    ("simdiff", "ddpm1000"): (0.7222, 3.5398, 0.6473, 10.0140, 0.0092, 19.5425, 0.1567),
    ("simdiff", "ddim50"): (0.7386, 3.4220, 0.7398, 10.0234, 0.0138, 22.2577, 0.1697),
}

#: alpha -> the seven columns (SimDiff, DDIM).
TABLE2: dict[float, tuple[float, ...]] = {
    0.01: (0.7289, 3.4511, 0.5867, 9.9143, 0.0291, 29.5284, 0.3670),
    0.05: (0.7358, 3.4302, 0.6493, 9.9733, 0.0180, 25.9204, 0.2609),
    0.10: (0.7386, 3.4220, 0.7398, 10.0234, 0.0138, 22.2577, 0.1697),
    0.20: (0.7369, 3.4262, 0.9197, 9.9931, 0.0102, 16.6901, 0.0835),
    0.30: (0.7386, 3.4204, 1.0313, 9.9537, 0.0164, 13.4422, 0.0400),
    0.40: (0.7403, 3.4110, 1.1164, 9.8795, 0.0180, 12.0631, 0.0216),
    0.50: (0.7386, 3.4030, 1.1896, 9.7724, 0.0132, 11.7828, 0.0175),
    0.60: (0.7369, 3.4372, 1.2693, 9.6999, 0.0125, 12.0161, 0.0126),
    0.70: (0.7341, 3.4781, 1.3627, 9.5699, 0.0068, 12.5174, 0.0110),
    0.80: (0.7205, 3.5378, 1.4878, 9.3586, 0.0036, 13.1213, 0.0118),
    0.90: (0.7089, 3.6088, 1.6542, 9.1211, 0.0041, 13.7288, 0.0143),
    1.00: (0.6926, 3.7348, 1.9055, 8.8614, 0.0081, 14.5198, 0.0154),
}

#: The paper's speed claim (PhysDiff time / SimDiff time per sample).
SPEEDUP_CLAIM: dict[str, float] = {"ddim50": 10.0, "ddpm1000": 2.0}

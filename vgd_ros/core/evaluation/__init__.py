"""Quality against ground truth and without it (DESIGN §6), for any decomposition or tracker.

:mod:`.metrics` judges one frame (coverage, empty ratios, adjusted Rand index, joints, clustering
baselines); :mod:`.sequence_metrics` judges a part model over a sequence (identity switches, joint
centre errors, tree-edit distances to the true and the articulated skeleton).
"""

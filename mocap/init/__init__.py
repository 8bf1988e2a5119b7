"""Automatic initialization (``mocap init``): pose at the starting and key frames, actor shape.

keypoints (MediaPipe -> COCO-17) -> ik (weighted DLT, Levenberg-Marquardt IK with limits and a
rest prior) -> shape (anny phenotype from limb lengths) -> silhouette (soft coverage vs the
person masks) -> pipeline (init.json); preview draws it, benchmark scores it on synthetic takes.
"""

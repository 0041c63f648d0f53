"""labarm.vision.features: SIFT features and the FLANN matcher — determinism of the index."""

from __future__ import annotations

import cv2
import numpy as np

from labarm.vision import PlanarPoseEstimator
from labarm.vision.features import FeatureMatcher, SiftDetector, to_gray
from labarm.vision.synthetic import SceneGenerator, SceneOptions, photo

SIZE = (0.18, 0.12)


def test_two_matchers_of_one_template_match_alike_whatever_ran_before():
    template = cv2.resize(photo("chelsea"), (360, 240), interpolation=cv2.INTER_AREA)
    scene = cv2.resize(photo("chelsea"), (300, 200), interpolation=cv2.INTER_AREA)
    sift = SiftDetector()
    train, query = sift.detect(to_gray(template)), sift.detect(to_gray(scene))
    assert len(train) > 100 and len(query) > 100
    a = FeatureMatcher(train).match(query)
    cv2.setRNGSeed(12345)  # another user of OpenCV's RNG in between
    cv2.flann_Index(np.random.default_rng(0).random((500, 8), dtype=np.float32), dict(algorithm=1, trees=4))
    b = FeatureMatcher(train).match(query)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = FeatureMatcher(train, seed=1).match(query)  # another seed: another index
    assert any(len(x) != len(y) or not np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_two_estimators_of_one_template_give_bit_identical_poses():
    template = cv2.resize(photo("chelsea"), (360, 240), interpolation=cv2.INTER_AREA)
    gen = SceneGenerator({"cat": (template, SIZE)}, np.random.default_rng(11), backgrounds=[photo("coffee")],
                         options=SceneOptions(p_absent=0.0, p_occluder=0.0, n_distractors=(0, 0)))
    frames = [gen.frame("cat", present=True) for _ in range(3)]
    first = PlanarPoseEstimator(template, SIZE, gen.K)
    poses = [first.estimate(f.rgb, f.depth_m) for f in frames]
    cv2.setRNGSeed(987)
    second = PlanarPoseEstimator(template, SIZE, gen.K)
    for f, p in zip(frames, poses, strict=True):
        q = second.estimate(f.rgb, f.depth_m)
        assert p.found and q.found
        np.testing.assert_array_equal(p.T_cam_obj, q.T_cam_obj)

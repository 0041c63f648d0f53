"""``labarm estimate`` and ``labarm bench vision`` end to end (small sizes)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from labarm.experiments.cli import main
from labarm.vision import save_rgbd
from labarm.vision.synthetic import SceneGenerator, SceneOptions, look_at_pose, photo


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("est")
    tex = cv2.resize(photo("rocket"), (320, 214), interpolation=cv2.INTER_AREA)
    gen = SceneGenerator({"r": (tex, (0.2, 0.134))}, np.random.default_rng(2), backgrounds=[photo("coffee")],
                         options=SceneOptions(n_distractors=(0, 0)))
    T = look_at_pose([0.05, -0.02, 0.6], math.radians(30), 0.5, 1.0)
    f = gen.frame("r", T_cam_obj=T, present=True, occluder=False)
    cv2.imwrite(str(d / "t.png"), cv2.cvtColor(tex, cv2.COLOR_RGB2BGR))
    save_rgbd(f.rgb, f.depth_m, d / "rgb.png", d / "depth.png")
    gen.K.save(d / "K.json")
    return d, T


def test_estimate_json(files, capsys):
    d, T = files
    rc = main(["estimate", "--template", str(d / "t.png"), "--size", "0.2", "0.134", "--rgb", str(d / "rgb.png"),
               "--depth", str(d / "depth.png"), "--intrinsics", str(d / "K.json"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["found"]
    T_est = np.array(out["T_cam_obj"])
    assert np.linalg.norm(T_est[:3, 3] - T[:3, 3]) < 3e-3
    assert len(out["quat_wxyz"]) == 4


def test_estimate_table_and_errors(files, capsys):
    d, _ = files
    rc = main(["estimate", "--template", str(d / "t.png"), "--size", "0.2", "0.134", "--rgb", str(d / "rgb.png"),
               "--intrinsics", str(d / "K.json")])
    text = capsys.readouterr().out
    assert rc == 0 and "T_cam_obj" in text and "depth used" in text
    rc = main(["estimate", "--template", str(d / "t.png"), "--size", "0.2", "0.134", "--rgb", str(d / "missing.png"),
               "--intrinsics", str(d / "K.json")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_bench_vision_smoke(capsys):
    rc = main(["bench", "vision", "--frames", "5", "--sequences", "1", "--seq-len", "4", "--no-graf", "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0
    s = res["synthetic"]
    assert s["labarm"]["frames"] == 5 and s["plain"]["frames"] == 5
    assert s["tracking"]["frames"] == 4
    for k in ("precision", "recall"):
        v = s["labarm"][k]
        assert v is None or 0.0 <= v <= 1.0

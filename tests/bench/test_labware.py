"""labarm.bench.labware's scenes: the vial kind (the 25 mm vial of labware.toml) and the labware
placed around each kind's object."""

from __future__ import annotations

import math

import numpy as np

from labarm.bench.labware import BENCH_TOP_Z, DISTRACTORS, KINDS, VIAL_H, VIAL_R, _object_entries


def test_vial_kind_stands_on_the_bench_label_facing_its_normal():
    assert "vial" in KINDS
    for seed in range(5):
        entries, name, target, facing = _object_entries(np.random.default_rng(seed), "vial", True)
        vial = next(e for e in entries if e["name"] == name)
        assert vial["kind"] == "vial" and vial["size"] == [VIAL_R, VIAL_H]
        # the target is the label's centre: on the surface, half the height above the bench
        assert math.isclose(target[2], BENCH_TOP_Z + VIAL_H / 2)
        assert np.allclose(np.linalg.norm(facing), 1.0) and abs(facing[2]) < 1e-12
        yaw = math.radians(vial["rpy_deg"][2])
        assert np.allclose(facing, [math.sin(yaw), -math.cos(yaw), 0.0])
        # the other labware around it: the three distractor kinds, the 45 mm bottle among them
        assert sorted(e["kind"] for e in entries if e is not vial) == sorted(DISTRACTORS)


def test_other_kinds_keep_their_scenes():
    """Adding the vial kind left the bottle's, fiducial's and microplate's scenes as they were:
    no vial among their distractors."""
    for kind in ("fiducial", "microplate", "bottle"):
        entries, *_ = _object_entries(np.random.default_rng(0), kind, False)
        assert sorted(e["kind"] for e in entries) == sorted(k for k in DISTRACTORS if k != kind)

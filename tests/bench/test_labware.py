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


def test_cylinder_error_parts_split_a_known_error():
    """A vial pose turned 1.5° about its true axis, its axis moved 0.2 mm sideways (to the camera's
    right) and 0.1 mm toward the camera, and raised 0.3 mm: each part comes back with its sign;
    the spin about the true axis is the turn plus the offset's own part (the label centre seen
    from the true axis); the truth against itself is all zeros."""
    from scipy.spatial.transform import Rotation

    from labarm.bench.labware import cylinder_error_parts

    r = 0.0125
    # the camera at the origin looking along +z at an upright vial 0.6 m away (up = camera −y), label 20° round
    a = np.array([0.0, -1.0, 0.0])
    c = np.array([0.0, 0.01, 0.6])  # on the optical axis: across the axis, the camera is straight along −z
    e1 = np.array([0.0, 0.0, -1.0])  # toward the camera, across the axis
    e2 = np.cross(a, e1)  # the camera's right (+x)
    assert np.allclose(e2, [1.0, 0.0, 0.0])

    def pose(axis_point, psi):
        z = math.cos(psi) * e1 + math.sin(psi) * e2
        T = np.eye(4)
        T[:3, 1], T[:3, 2], T[:3, 0] = a, z, np.cross(a, z)
        T[:3, 3] = axis_point + r * z
        return T

    T = pose(c, math.radians(20.0))
    zero = cylinder_error_parts(T, T, r)
    assert abs(zero["psi_deg"] - 20.0) < 1e-9
    assert all(abs(zero[k]) < 1e-9 for k in ("tilt_deg", "axis_offset_mm", "axis_depth_mm", "height_mm", "spin_deg", "spin_true_axis_deg"))
    ce = c + 0.0002 * e2 + 0.0001 * e1 + 0.0003 * a
    Te = pose(ce, math.radians(21.5))
    p = cylinder_error_parts(Te, T, r)
    assert abs(p["axis_offset_mm"] - 0.2) < 1e-9 and abs(p["axis_depth_mm"] - 0.1) < 1e-9 and abs(p["height_mm"] - 0.3) < 1e-9
    assert abs(p["spin_deg"] - 1.5) < 1e-9 and p["tilt_deg"] < 1e-6
    # the label centre about the true axis: independently, the angle of (Te's origin − c) across the axis
    q = Te[:3, 3] - c
    q = q - (q @ a) * a
    expect = math.degrees(math.atan2(q @ e2, q @ e1)) - 20.0
    assert abs(p["spin_true_axis_deg"] - expect) < 1e-9 and abs(p["spin_true_axis_deg"] - 1.5) > 0.3
    # a tilt: the estimate's axis turned 0.7° about the camera's view direction
    Rt = Rotation.from_rotvec(np.radians(0.7) * np.array([0.0, 0.0, 1.0])).as_matrix()
    Tt = T.copy()
    Tt[:3, :3] = Rt @ T[:3, :3]
    assert abs(cylinder_error_parts(Tt, T, r)["tilt_deg"] - 0.7) < 1e-9


def test_against_loads_the_detector_of_a_revision():
    """``--against REV`` imports labarm/vision/cylinder.py as of a git revision beside this one;
    a revision that does not exist is an InputError naming it (exit 2 on the CLI)."""
    import shutil
    import subprocess
    from pathlib import Path

    import pytest

    from labarm.bench.labware import cylinder_module_at
    from labarm.errors import InputError

    root = Path(__file__).resolve().parents[2]
    if shutil.which("git") is None or subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    mod = cylinder_module_at("HEAD")
    assert mod.__name__ == "_labarm_cylinder_at_HEAD" and hasattr(mod, "CylinderDetector")
    assert not Path(mod.__file__).exists()  # the temporary copy is gone once imported
    import labarm.vision.cylinder as now

    assert mod.CylinderDetector is not now.CylinderDetector
    with pytest.raises(InputError, match="no-such-rev"):
        cylinder_module_at("no-such-rev")

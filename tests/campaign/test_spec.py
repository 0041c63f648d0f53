"""Randomisation specs: field-named errors, determinism, staying inside the ranges, apply."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labarm.campaign import apply, check_spec, find_spec, sample, spec_from_dict
from labarm.errors import CampaignError
from labarm.scenario import default_scenario

FULL = {
    "objects": {"book": {"dx_m": [-0.01, 0.01], "dy_m": [-0.02, 0.02], "dyaw_deg": [-5, 5], "textures": ["builtin:book_cover", "builtin:reagent_label"]}},
    "lights": {"intensity": [0.7, 1.3], "tilt_deg": [0, 15]},
    "cameras": {"depth_noise_k": [0.0, 0.002]},
    "cell": {"vision_latency_s": [0.05, 0.1], "drop_rate": [0.0, 0.05]},
    "occlusions": [{"camera": "wrist", "probability": 0.5, "start_s": [1.0, 2.0], "duration_s": [0.1, 0.3]}],
}


@pytest.mark.parametrize("data, field", [
    ({"objects": {"book": {"dy": [0, 1]}}}, "objects.book.dy: unknown key"),
    ({"objects": {"book": {"dy_m": [0.02, -0.02]}}}, "objects.book.dy_m: low 0.02 exceeds high -0.02"),
    ({"objects": {"book": {"dy_m": "wide"}}}, "objects.book.dy_m: expected [low, high]"),
    ({"objects": {"book": {"dyaw_deg": [-200, 0]}}}, "objects.book.dyaw_deg: [-200, 0] deg is out of range"),
    ({"objects": {"book": {"textures": []}}}, "objects.book.textures: expected a non-empty list"),
    ({"lights": {"intensity": [0.5, 1.5], "color": 1}}, "lights.color: unknown key"),
    ({"cell": {"drop_rate": [0, 1.0]}}, "cell.drop_rate: [0, 1] is out of range"),
    ({"occlusions": [{"camera": "wrist", "start_s": 1}]}, "occlusions[0].duration_s: required"),
    ({"occlusions": [{"camera": "wrist", "start_s": 1, "duration_s": 1, "probability": 2}]}, "occlusions[0].probability"),
    ({"weather": 1}, "weather: unknown key"),
])
def test_errors_name_the_field(data, field):
    with pytest.raises(CampaignError) as e:
        spec_from_dict(data)
    assert str(e.value).startswith(field), str(e.value)


def test_names_checked_against_the_scenario():
    scn = default_scenario()
    with pytest.raises(CampaignError, match=r"^objects\.cup: unknown object .* known: book"):
        check_spec(spec_from_dict({"objects": {"cup": {"dy_m": 0.01}}}), scn)
    with pytest.raises(CampaignError, match=r"^occlusions\[0\]\.camera: unknown camera 'top'; known: scene, wrist"):
        check_spec(spec_from_dict({"occlusions": [{"camera": "top", "start_s": 1, "duration_s": 1}]}), scn)
    with pytest.raises(CampaignError, match=r"^objects\.book\.speed_mps: the object has no Linear motion"):
        check_spec(spec_from_dict({"objects": {"book": {"speed_mps": [0, 0.05]}}}), scn)


def test_sampling_is_a_pure_function_of_spec_and_seed():
    spec = spec_from_dict(FULL)
    a = [sample(spec, s) for s in range(30)]
    assert a == [sample(spec_from_dict(FULL), s) for s in range(30)]
    assert len({p["objects"]["book"]["dy_m"] for p in a}) == 30  # seeds differ
    # one stream per quantity: varying one more field leaves the others' draws unchanged
    fewer = spec_from_dict({"objects": {"book": {"dy_m": [-0.02, 0.02]}}})
    assert [sample(fewer, s)["objects"]["book"]["dy_m"] for s in range(30)] == [p["objects"]["book"]["dy_m"] for p in a]


def test_samples_stay_inside_the_ranges_and_cover_them():
    spec = spec_from_dict(FULL)
    ps = [sample(spec, s) for s in range(400)]
    for key, lo, hi in [("dx_m", -0.01, 0.01), ("dy_m", -0.02, 0.02), ("dyaw_deg", -5, 5)]:
        xs = np.array([p["objects"]["book"][key] for p in ps])
        assert xs.min() >= lo and xs.max() <= hi
        assert xs.min() < lo + 0.05 * (hi - lo) and xs.max() > hi - 0.05 * (hi - lo)  # not a constant
    for key, lo, hi in [("light_intensity", 0.7, 1.3), ("light_tilt_deg", 0, 15), ("depth_noise_k", 0, 0.002), ("vision_latency_s", 0.05, 0.1), ("drop_rate", 0, 0.05)]:
        xs = np.array([p[key] for p in ps])
        assert xs.min() >= lo and xs.max() <= hi, key
    tex = [p["objects"]["book"]["texture"] for p in ps]
    assert set(tex) == {"builtin:book_cover", "builtin:reagent_label"}
    occluded = [p["occlusions"]["wrist"][0] for p in ps if "occlusions" in p]
    assert 150 < len(occluded) < 250  # probability 0.5 of 400
    for t0, t1 in occluded:
        assert 1.0 <= t0 <= 2.0 and 0.1 <= t1 - t0 <= 0.3


def test_apply_moves_the_object_and_sets_the_cell_options():
    scn = default_scenario()
    spec = spec_from_dict(FULL)
    p = sample(spec, 5)
    out, kw = apply(scn, p, seed=5)
    T0, T1 = scn.object("book").pose.matrix, out.object("book").pose.matrix
    d = p["objects"]["book"]
    assert np.allclose(T1[:3, 3] - T0[:3, 3], [d["dx_m"], d["dy_m"], 0.0], atol=1e-12)
    yaw = math.atan2(*(T1[:3, :3] @ T0[:3, :3].T)[[1, 0], 0])
    assert math.degrees(yaw) == pytest.approx(d["dyaw_deg"], abs=1e-9)
    assert (T1[:3, :3] @ T0[:3, :3].T)[2, 2] == pytest.approx(1.0)  # about the vertical only
    assert out.object("book").texture.source == d["texture"]
    assert [c.depth_noise_k for c in out.cameras] == [p["depth_noise_k"]] * len(scn.cameras)
    for a, b in zip(scn.lights, out.lights):
        assert b.diffuse == pytest.approx(tuple(min(1.0, x * p["light_intensity"]) for x in a.diffuse))
        cos = np.dot(a.dir, b.dir) / np.linalg.norm(a.dir) / np.linalg.norm(b.dir)
        assert math.degrees(math.acos(min(1.0, cos))) == pytest.approx(p["light_tilt_deg"], abs=1e-6)
    assert kw["vision_latency_s"] == p["vision_latency_s"] and kw["drop_rate"] == p["drop_rate"]
    assert isinstance(kw["rng"], np.random.Generator)
    assert apply(scn, {}, seed=0)[0] is scn  # nothing varied: the scenario itself


def test_shipped_place_book_spec():
    spec = find_spec("place_book")
    check_spec(spec, default_scenario())
    (book,) = spec.objects
    assert (book.dy_m.low, book.dy_m.high, book.dyaw_deg.low, book.dyaw_deg.high) == (-0.02, 0.02, -5.0, 5.0)
    assert spec.light_intensity is not None and spec.depth_noise_k is not None
    with pytest.raises(CampaignError, match="shipped: place_book"):
        find_spec("nope")


def test_a_moved_rack_carries_the_objects_in_its_pockets():
    """The labware cell's vial stands in vial_rack_a's pocket A1: moving that rack moves the vial
    by the same world transform (it stays on the pocket's floor, at the same place in the slot);
    moving vial_rack_b (empty) or the nest leaves every object where it was."""
    from labarm.campaign.spec import objects_held_by
    from labarm.scenario import DEFAULT_SCENARIO_PATH, load_scenario

    scn = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware.toml")
    assert [o.name for o in objects_held_by(scn, scn.fixture("vial_rack_a"))] == ["vial"]
    assert objects_held_by(scn, scn.fixture("vial_rack_b")) == []
    out, _ = apply(scn, {"fixtures": {"vial_rack_a": {"dx_m": 0.02, "dy_m": -0.01, "dyaw_deg": 10.0}}})
    slot0 = dict(scn.fixture("vial_rack_a").slots())["vial_rack_a_A1"]
    slot1 = dict(out.fixture("vial_rack_a").slots())["vial_rack_a_A1"]
    v0, v1 = scn.object("vial").pose.matrix, out.object("vial").pose.matrix
    np.testing.assert_allclose(np.linalg.inv(slot1) @ v1, np.linalg.inv(slot0) @ v0, atol=1e-12)
    assert not np.allclose(v0, v1)
    for o in scn.objects:
        if o.name != "vial":
            np.testing.assert_array_equal(out.object(o.name).pose.matrix, o.pose.matrix)
    fixtures = {"vial_rack_b": {"dx_m": 0.03, "dyaw_deg": -10.0}}
    fixtures.update({n.name: {"dy_m": 0.02} for n in scn.nests})
    out, _ = apply(scn, {"fixtures": fixtures})
    for o in scn.objects:
        np.testing.assert_array_equal(out.object(o.name).pose.matrix, o.pose.matrix)
    # a plate seated in the nest moves with it; one beside the nest does not
    from labarm.lie import make_transform
    from labarm.scenario import Pose

    nest = scn.fixture("reader_nest")
    plate = scn.object("microplate")
    seated = scn.with_object("microplate", pose=Pose.from_matrix(nest.T_world_seat @ make_transform(None, [0, 0, plate.size[2]])))
    assert [o.name for o in objects_held_by(seated, nest)] == ["microplate"]
    beside = scn.with_object("microplate", pose=Pose.from_matrix(nest.T_world_seat @ make_transform(None, [0.08, 0, plate.size[2]])))
    assert objects_held_by(beside, nest) == []
    out, _ = apply(seated, {"fixtures": {"reader_nest": {"dx_m": 0.01, "dyaw_deg": 5.0}}})
    np.testing.assert_allclose(np.linalg.inv(out.fixture("reader_nest").T_world_seat) @ out.object("microplate").pose.matrix,
                               make_transform(None, [0, 0, plate.size[2]]), atol=1e-12)

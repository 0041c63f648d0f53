"""Randomisation specs: field-named errors, determinism, staying inside the ranges, apply."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labarm.campaign import apply, check_spec, find_spec, sample, spec_from_dict
from labarm.campaign.spec import Range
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
    # the cell's generator: seeded by the trial's seed, 0 when none is given
    assert apply(scn, {})[1]["rng"].random() == np.random.default_rng([0, 0xCE11]).random()
    assert apply(scn, {}, seed=9)[1]["rng"].random() == np.random.default_rng([9, 0xCE11]).random()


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


# -- every message in full, every limit at its boundary (the mutation run of campaign_spec) -------
def _err(data) -> str:
    with pytest.raises(CampaignError) as e:
        spec_from_dict(data)
    return str(e.value)


@pytest.mark.parametrize("data, message", [
    ("not a table", "spec: expected a table/mapping, got str"),
    ({"name": ""}, "name: expected a non-empty string, got ''"),
    ({"name": 3}, "name: expected a non-empty string, got 3"),
    ({"objects": []}, "objects: expected a table/mapping, got list"),
    ({"objects": {"book": 1}}, "objects.book: expected a table/mapping, got int"),
    ({"objects": {"book": {"textures": "builtin:x"}}},
     "objects.book.textures: expected a non-empty list of texture names (\"builtin:…\" or paths), got 'builtin:x'"),
    ({"objects": {"book": {"textures": ["a", ""]}}},
     "objects.book.textures: expected a non-empty list of texture names (\"builtin:…\" or paths), got ['a', '']"),
    ({"objects": {"book": {"textures": ["a", 3]}}},
     "objects.book.textures: expected a non-empty list of texture names (\"builtin:…\" or paths), got ['a', 3]"),
    ({"objects": {"book": {"dx_m": True}}}, "objects.book.dx_m: expected [low, high] (two finite numbers) or one number, got True"),
    ({"objects": {"book": {"dx_m": [0, 0.1, 0.2]}}}, "objects.book.dx_m: expected [low, high] (two finite numbers) or one number, got [0, 0.1, 0.2]"),
    ({"objects": {"book": {"dx_m": [0, float("nan")]}}}, "objects.book.dx_m: expected [low, high] (two finite numbers) or one number, got [0, nan]"),
    ({"objects": {"book": {"dx_m": float("inf")}}}, "objects.book.dx_m: expected [low, high] (two finite numbers) or one number, got inf"),
    ({"objects": {"book": {"dx_m": [0.5, 0.25]}}}, "objects.book.dx_m: low 0.5 exceeds high 0.25; write [low, high]"),
    ({"objects": {"book": {"dx_m": [-1.5, 0]}}}, "objects.book.dx_m: [-1.5, 0] m is out of range; allowed: -1 … 1 m"),
    ({"objects": {"book": {"dz_m": 1.01}}}, "objects.book.dz_m: [1.01, 1.01] m is out of range; allowed: -1 … 1 m"),
    ({"objects": {"book": {"dyaw_deg": [0, 180.5]}}}, "objects.book.dyaw_deg: [0, 180.5] deg is out of range; allowed: -180 … 180 deg"),
    ({"objects": {"book": {"speed_mps": [-0.1, 0.1]}}}, "objects.book.speed_mps: [-0.1, 0.1] m/s is out of range; allowed: 0 … 10 m/s"),
    ({"objects": {"book": {"speed_mps": 10.5}}}, "objects.book.speed_mps: [10.5, 10.5] m/s is out of range; allowed: 0 … 10 m/s"),
    ({"fixtures": []}, "fixtures: expected a table/mapping, got list"),
    ({"fixtures": {"rack": {"dz_m": 0.1}}}, "fixtures.rack.dz_m: unknown key; allowed here: dx_m, dy_m, dyaw_deg"),
    ({"fixtures": {"rack": {"dx_m": [-1.1, 0]}}}, "fixtures.rack.dx_m: [-1.1, 0] m is out of range; allowed: -1 … 1 m"),
    ({"fixtures": {"rack": {"dyaw_deg": -181}}}, "fixtures.rack.dyaw_deg: [-181, -181] deg is out of range; allowed: -180 … 180 deg"),
    ({"lights": {"intensity": [0, 5.5]}}, "lights.intensity: [0, 5.5] is out of range; allowed: 0 … 5"),
    ({"lights": {"intensity": -0.1}}, "lights.intensity: [-0.1, -0.1] is out of range; allowed: 0 … 5"),
    ({"lights": {"tilt_deg": [0, 91]}}, "lights.tilt_deg: [0, 91] deg is out of range; allowed: 0 … 90 deg"),
    ({"lights": 2}, "lights: expected a table/mapping, got int"),
    ({"cameras": {"depth_noise_k": 0.2}}, "cameras.depth_noise_k: [0.2, 0.2] 1/m is out of range; allowed: 0 … 0.1 1/m"),
    ({"cameras": {"fov": 1}}, "cameras.fov: unknown key; allowed here: depth_noise_k"),
    ({"cell": {"vision_latency_s": [0, 2.5]}}, "cell.vision_latency_s: [0, 2.5] s is out of range; allowed: 0 … 2 s"),
    ({"cell": {"drop_rate": [0, 0.96]}}, "cell.drop_rate: [0, 0.96] is out of range; allowed: 0 … 0.95"),
    ({"cell": {"speed": 1}}, "cell.speed: unknown key; allowed here: vision_latency_s, drop_rate"),
    ({"occlusions": {"camera": "wrist"}}, "occlusions: expected a list of tables ([[occlusions]]), got dict"),
    ({"occlusions": [3]}, "occlusions[0]: expected a table/mapping, got int"),
    ({"occlusions": [{"start_s": 1, "duration_s": 1}]}, "occlusions[0].camera: required"),
    ({"occlusions": [{"camera": "w", "duration_s": 1}]}, "occlusions[0].start_s: required"),
    ({"occlusions": [{"camera": 5, "start_s": 1, "duration_s": 1}]}, "occlusions[0].camera: expected a camera name, got 5"),
    ({"occlusions": [{"camera": "w", "start_s": 1, "duration_s": 1, "probability": -0.1}]},
     "occlusions[0].probability: expected a number in [0, 1], got -0.1"),
    ({"occlusions": [{"camera": "w", "start_s": 1, "duration_s": 1, "probability": True}]},
     "occlusions[0].probability: expected a number in [0, 1], got True"),
    ({"occlusions": [{"camera": "w", "start_s": 1, "duration_s": 1, "probability": float("nan")}]},
     "occlusions[0].probability: expected a number in [0, 1], got nan"),
    ({"occlusions": [{"camera": "w", "start_s": [0, 1e4 + 1], "duration_s": 1}]},
     "occlusions[0].start_s: [0, 10001] s is out of range; allowed: 0 … 10000 s"),
    ({"occlusions": [{"camera": "w", "start_s": 0, "duration_s": -1}]},
     "occlusions[0].duration_s: [-1, -1] s is out of range; allowed: 0 … 10000 s"),
    ({"occlusions": [{"camera": "w", "start_s": 0, "duration_s": 1, "p": 1}]},
     "occlusions[0].p: unknown key; allowed here: camera, probability, start_s, duration_s"),
])
def test_every_message_in_full(data, message):
    assert _err(data) == message


def test_every_limit_itself_is_allowed():
    spec = spec_from_dict({
        "name": "edges",
        "objects": {"book": {"dx_m": [-1, 1], "dy_m": 1, "dz_m": -1, "dyaw_deg": [-180, 180], "speed_mps": [0, 10], "textures": ["a"]}},
        "fixtures": {"rack": {"dx_m": -1, "dy_m": [0, 1], "dyaw_deg": 180}},
        "lights": {"intensity": [0, 5], "tilt_deg": [0, 90]},
        "cameras": {"depth_noise_k": [0, 0.1]},
        "cell": {"vision_latency_s": [0, 2], "drop_rate": [0, 0.95]},
        "occlusions": [{"camera": "w", "start_s": [0, 1e4], "duration_s": 1e4, "probability": 0},
                       {"camera": "w", "start_s": 0, "duration_s": [0, 0], "probability": 1}],
    })
    (book,) = spec.objects
    assert (book.dx_m, book.dy_m, book.dz_m) == (Range(-1, 1), Range(1, 1), Range(-1, -1))
    assert (book.dyaw_deg, book.speed_mps, book.textures) == (Range(-180, 180), Range(0, 10), ("a",))
    (rack,) = spec.fixtures
    assert (rack.name, rack.dx_m, rack.dy_m, rack.dyaw_deg) == ("rack", Range(-1, -1), Range(0, 1), Range(180, 180))
    assert spec.light_intensity == Range(0, 5) and spec.light_tilt_deg == Range(0, 90)
    assert spec.depth_noise_k == Range(0, 0.1) and spec.vision_latency_s == Range(0, 2) and spec.drop_rate == Range(0, 0.95)
    assert [(o.camera, o.probability, o.start_s, o.duration_s) for o in spec.occlusions] == [
        ("w", 0.0, Range(0, 1e4), Range(1e4, 1e4)), ("w", 1.0, Range(0, 0), Range(0, 0))]
    assert all(type(x) is float for x in (book.dx_m.low, book.dy_m.high, spec.occlusions[0].probability))
    assert spec.name == "edges" and spec.source is None
    # probability 0: never occluded; 1: always, for the given span
    for s in range(20):
        p = sample(spec, s)
        assert p["occlusions"] == {"w": [[0.0, 0.0]]}
    empty = spec_from_dict({})
    assert empty == spec_from_dict({}) and empty.name == "spec" and empty.objects == () and empty.light_intensity is None
    assert sample(empty, 3) == {}


def test_range_draws():
    rng = np.random.default_rng(0)
    assert Range(0.25, 0.25).draw(rng) == 0.25 and type(Range(1, 1).draw(rng)) is float
    xs = [Range(-1.0, 2.0).draw(np.random.default_rng(s)) for s in range(200)]
    assert min(xs) >= -1.0 and max(xs) <= 2.0 and max(xs) - min(xs) > 2.5 and all(type(x) is float for x in xs)
    assert Range(-1.0, 2.0).draw(np.random.default_rng(7)) == float(np.random.default_rng(7).uniform(-1.0, 2.0))


def test_sample_checks_the_seed_and_keeps_only_what_varies():
    spec = spec_from_dict(FULL)
    for bad in (-1, True, 1.5, "3"):
        with pytest.raises(CampaignError, match=rf"^seed: expected an integer ≥ 0, got {bad!r}$".replace("(", r"\(").replace(")", r"\)")):
            sample(spec, bad)
    assert sample(spec, np.int64(4)) == sample(spec, 4)
    p = sample(spec, 0)
    assert set(p) == {"objects", "light_intensity", "light_tilt_deg", "light_azimuth_deg", "depth_noise_k", "vision_latency_s", "drop_rate"} | (
        {"occlusions"} if "occlusions" in p else set())
    assert set(p["objects"]["book"]) == {"dx_m", "dy_m", "dyaw_deg", "texture"}
    assert -180.0 <= p["light_azimuth_deg"] <= 180.0
    only = spec_from_dict({"fixtures": {"rack": {"dyaw_deg": [-5, 5]}}, "objects": {"book": {"speed_mps": 0.03}}})
    q = sample(only, 2)
    assert set(q) == {"fixtures", "objects"} and set(q["fixtures"]["rack"]) == {"dyaw_deg"} and q["objects"]["book"] == {"speed_mps": 0.03}
    assert -5 <= q["fixtures"]["rack"]["dyaw_deg"] <= 5
    # every quantity has its own stream: two fixtures, two objects drawn independently
    two = spec_from_dict({"fixtures": {"a": {"dx_m": [-1, 1]}, "b": {"dx_m": [-1, 1]}}})
    draws = [sample(two, s)["fixtures"] for s in range(10)]
    assert all(d["a"]["dx_m"] != d["b"]["dx_m"] for d in draws)
    assert len({d["a"]["dx_m"] for d in draws}) == 10


def test_apply_speed_texture_and_tilt(tmp_path):
    """A Linear motion keeps its direction at the drawn speed; a texture path is resolved; a
    light tilt turns every light's direction by exactly the angle; no tilt keeps the directions."""
    from labarm.scenario import DEFAULT_SCENARIO_PATH, Linear, load_scenario

    base = load_scenario(DEFAULT_SCENARIO_PATH.parent / "tracking.yaml")
    scn = base.with_object(base.objects[0].name, motion=Linear(velocity_mps=(0.03, -0.04, 0.0), duration_s=5.0), dynamic=True)
    mover = scn.objects[0]
    v0 = np.asarray(mover.motion.velocity_mps, float)
    (tmp_path / "cover.png").write_bytes(b"")
    out, kw = apply(scn, {"objects": {mover.name: {"speed_mps": 0.05, "texture": str(tmp_path / "cover.png")}}}, seed=3)
    v1 = np.asarray(out.object(mover.name).motion.velocity_mps, float)
    assert np.linalg.norm(v1) == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(v1 / np.linalg.norm(v1), v0 / np.linalg.norm(v0), atol=1e-12)
    tex = out.object(mover.name).texture
    assert tex.path == (tmp_path / "cover.png").resolve()
    out, _ = apply(scn, {"objects": {mover.name: {"texture": "builtin:reagent_label"}}})
    assert out.object(mover.name).texture.source == "builtin:reagent_label" and out.object(mover.name).texture.path is None
    out, _ = apply(scn, {"light_intensity": 0.5})
    assert [lt.dir for lt in out.lights] == [lt.dir for lt in scn.lights]
    out, _ = apply(scn, {"light_tilt_deg": 20.0, "light_azimuth_deg": 90.0})
    for a, b in zip(scn.lights, out.lights):
        cos = np.dot(a.dir, b.dir) / np.linalg.norm(a.dir) / np.linalg.norm(b.dir)
        assert math.degrees(math.acos(min(1.0, cos))) == pytest.approx(20.0, abs=1e-9)
        assert b.diffuse == a.diffuse
    other, _ = apply(scn, {"light_tilt_deg": 20.0, "light_azimuth_deg": -90.0})
    assert all(not np.allclose(b.dir, c.dir) for b, c in zip(out.lights, other.lights))  # the azimuth matters
    assert kw["rng"].random() == np.random.default_rng([3, 0xCE11]).random()
    _, kw = apply(scn, {"occlusions": {"wrist": [[1.0, 1.5]]}})
    assert kw["occlusions"] == {"wrist": [(1.0, 1.5)]} and "vision_latency_s" not in kw and "drop_rate" not in kw


def test_load_and_find_spec_messages(tmp_path):
    from labarm.campaign.spec import load_spec, shipped_specs

    assert "place_book" in shipped_specs() and shipped_specs() == sorted(shipped_specs())
    with pytest.raises(CampaignError, match=r"^randomisation spec '.*nope\.toml': no such file; shipped: "):
        load_spec(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(CampaignError, match=r"^randomisation spec bad\.toml: TOML syntax error: "):
        load_spec(bad)
    y = tmp_path / "v.yaml"
    y.write_text("objects:\n  book:\n    dy_m: [-0.01, 0.01]\n")
    s = load_spec(y)
    assert s.name == "v" and s.source == y.resolve() and s.objects[0].dy_m == Range(-0.01, 0.01)
    (tmp_path / "empty.yml").write_text("")
    assert load_spec(tmp_path / "empty.yml").name == "empty"
    (tmp_path / "broken.yml").write_text("a: [1,\n")
    with pytest.raises(CampaignError, match=r"^randomisation spec broken\.yml: YAML syntax error: "):
        load_spec(tmp_path / "broken.yml")
    (tmp_path / "spec.json").write_text("{}")
    with pytest.raises(CampaignError, match=r"^randomisation spec: 'spec\.json' has suffix '\.json'; expected \.toml, \.yaml or \.yml$"):
        load_spec(tmp_path / "spec.json")
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("weather = 1\n")
    with pytest.raises(CampaignError, match=r"^randomisation spec wrong\.toml: weather: unknown key"):
        load_spec(wrong)
    assert find_spec(str(y)).name == "v" and find_spec(y).name == "v"
    assert find_spec("place_book").source.name == "place_book.toml"
    with pytest.raises(CampaignError, match=r"^randomisation spec 'nothing': neither a file nor a shipped spec; shipped: place_book"):
        find_spec("nothing")


def test_check_spec_fixture_and_camera_messages():
    from labarm.scenario import DEFAULT_SCENARIO_PATH, load_scenario

    scn = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware.toml")
    check_spec(spec_from_dict({"fixtures": {"vial_rack_b": {"dx_m": 0.01}}, "objects": {"vial": {"dyaw_deg": 1}}}), scn)
    with pytest.raises(CampaignError) as e:
        check_spec(spec_from_dict({"fixtures": {"shelf": {"dx_m": 0.01}}}), scn)
    assert str(e.value) == "fixtures.shelf: unknown rack or nest in scenario 'labware'; known: bottle_rack, vial_rack_a, vial_rack_b, reader_nest"
    with pytest.raises(CampaignError) as e:
        check_spec(spec_from_dict({"fixtures": {"rack": {"dx_m": 0.01}}}), default_scenario())
    assert str(e.value).endswith("known: none")
    with pytest.raises(CampaignError) as e:
        check_spec(spec_from_dict({"objects": {"vial": {"speed_mps": 0.01}}}), scn)
    assert str(e.value) == "objects.vial.speed_mps: the object has no Linear motion in scenario 'labware' (it has none)"


# -- reproducibility: the recorded draws of a seed ---------------------------------------------------
RECORDED = {
    "objects": {"book": {"dx_m": [-0.01, 0.01], "dy_m": [-0.02, 0.02], "dyaw_deg": [-5, 5], "textures": ["builtin:book_cover", "builtin:reagent_label"]}},
    "fixtures": {"rack": {"dx_m": [-0.01, 0.01], "dyaw_deg": [-3, 3]}},
    "lights": {"intensity": [0.7, 1.3], "tilt_deg": [0, 15]},
    "cameras": {"depth_noise_k": [0.0, 0.002]},
    "cell": {"vision_latency_s": [0.05, 0.1], "drop_rate": [0.0, 0.05]},
    "occlusions": [{"camera": "wrist", "probability": 0.5, "start_s": [1.0, 2.0], "duration_s": [0.1, 0.3]}],
}


def test_a_seed_gives_the_recorded_draws():
    """A campaign's result rows store the seed, and a seed must give the same trial on any
    executor and after an upgrade: one PCG64 stream per quantity keyed by (seed, 0x1ABA, the
    quantity's name). These values were recorded on 22 Dec 2026 (numpy of requirements.lock); a
    change to the keys or the draws changes every recorded campaign's trials."""
    want = {"objects": {"book": {"dx_m": 0.0017627373979800295, "dy_m": -0.013729410980692691, "dyaw_deg": -1.244568508151259,
                                 "texture": "builtin:book_cover"}},
            "fixtures": {"rack": {"dx_m": 0.006152101355211164, "dyaw_deg": 1.454439092853531}},
            "light_intensity": 1.1673244149255786, "light_tilt_deg": 10.798405908316687, "light_azimuth_deg": 162.10928988922615,
            "depth_noise_k": 0.0010094356421922741, "vision_latency_s": 0.07992120456780742, "drop_rate": 0.013996951952951054,
            "occlusions": {"wrist": [[1.4421224501715035, 1.7005980046249705]]}}
    assert sample(spec_from_dict(RECORDED), 7) == want
    assert sample(spec_from_dict(RECORDED), 8)["light_azimuth_deg"] == -94.90620917424972
    two = spec_from_dict({"objects": {"book": {"textures": ["builtin:book_cover", "builtin:reagent_label"]}},
                          "occlusions": [{"camera": "wrist", "probability": 0.5, "start_s": [1.0, 2.0], "duration_s": [0.1, 0.3]},
                                         {"camera": "scene", "probability": 0.5, "start_s": 1, "duration_s": 1}]})
    picks = "".join("b" if sample(two, s)["objects"]["book"]["texture"].endswith("cover") else "r" for s in range(16))
    assert picks == "rbbrrrrbbrrbrrrb"
    assert [sorted(sample(two, s).get("occlusions", {})) for s in range(8)] == [
        [], ["scene", "wrist"], [], ["scene"], ["wrist"], [], ["wrist"], ["wrist"]]
    az = [sample(spec_from_dict({"lights": {"tilt_deg": 5}}), s)["light_azimuth_deg"] for s in range(300)]
    assert -180.0 <= min(az) < -170.0 and 170.0 < max(az) <= 180.0


def test_apply_moves_by_each_offset_alone():
    """Each of dx, dy, dz, dyaw alone moves the object by exactly that (the others 0: no turn
    from a default, no shift); a rack moved keeps its layout pose for the world model, and a
    second move keeps the first layout pose."""
    from labarm.scenario import DEFAULT_SCENARIO_PATH, load_scenario

    scn = default_scenario()
    T0 = scn.object("book").pose.matrix
    for key, value in (("dx_m", 0.01), ("dy_m", -0.02), ("dz_m", 0.005), ("dyaw_deg", 4.0)):
        T1 = apply(scn, {"objects": {"book": {key: value}}})[0].object("book").pose.matrix
        shift = T1[:3, 3] - T0[:3, 3]
        want = np.zeros(3)
        if key != "dyaw_deg":
            want["xyz".index(key[1])] = value
        np.testing.assert_allclose(shift, want, atol=1e-15)
        yaw = math.degrees(math.atan2(*(T1[:3, :3] @ T0[:3, :3].T)[[1, 0], 0]))
        assert yaw == pytest.approx(value if key == "dyaw_deg" else 0.0, abs=1e-12)
    assert apply(scn, {"objects": {"book": {"texture": "builtin:reagent_label"}}})[0].object("book").pose.matrix.tolist() == T0.tolist()
    lab = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware.toml")
    f0 = lab.fixture("vial_rack_b")
    once = apply(lab, {"fixtures": {"vial_rack_b": {"dx_m": 0.01}}})[0]
    assert once.fixture("vial_rack_b").layout_pose == f0.pose
    np.testing.assert_allclose(once.fixture("vial_rack_b").pose.matrix[:3, 3] - f0.pose.matrix[:3, 3], [0.01, 0, 0], atol=1e-15)
    np.testing.assert_array_equal(once.fixture("vial_rack_b").pose.matrix[:3, :3], f0.pose.matrix[:3, :3])
    twice = apply(once, {"fixtures": {"vial_rack_b": {"dy_m": 0.01}}})[0]
    assert twice.fixture("vial_rack_b").layout_pose == f0.pose


def test_apply_speed_of_a_still_or_other_motion_and_light_clipping():
    from labarm.scenario import DEFAULT_SCENARIO_PATH, Linear, load_scenario

    base = load_scenario(DEFAULT_SCENARIO_PATH.parent / "tracking.yaml")
    name = base.objects[0].name
    circ = base.object(name).motion
    out, _ = apply(base, {"objects": {name: {"speed_mps": 0.08}}})
    assert out.object(name).motion == circ  # only a Linear motion has a speed to set
    still = base.with_object(name, motion=Linear(velocity_mps=(0.0, 0.0, 0.0), duration_s=5.0))
    out, _ = apply(still, {"objects": {name: {"speed_mps": 0.08}}})
    assert out.object(name).motion.velocity_mps == (0.0, 0.0, 0.0)  # no direction to keep: unchanged
    moving = base.with_object(name, motion=Linear(velocity_mps=(0.3, -0.4, 0.0), duration_s=5.0))  # 0.5 m/s
    out, _ = apply(moving, {"objects": {name: {"speed_mps": 0.08}}})
    np.testing.assert_allclose(out.object(name).motion.velocity_mps, (0.048, -0.064, 0.0), atol=1e-15)
    bright, _ = apply(base, {"light_intensity": 5.0})
    assert all(c == min(1.0, 5.0 * a) for lt0, lt in zip(base.lights, bright.lights) for a, c in zip(lt0.diffuse, lt.diffuse))
    dim, _ = apply(base, {"light_intensity": 0.5})
    assert [lt.diffuse for lt in dim.lights] == [tuple(0.5 * c for c in lt.diffuse) for lt in base.lights]
    # a tilt without an azimuth is the tilt at azimuth 0
    a, _ = apply(base, {"light_tilt_deg": 10.0})
    b, _ = apply(base, {"light_tilt_deg": 10.0, "light_azimuth_deg": 0.0})
    assert [lt.dir for lt in a.lights] == [lt.dir for lt in b.lights]
    tex, _ = apply(base, {"objects": {name: {"texture": "covers/other.png"}}})
    assert tex.object(name).texture.source == "covers/other.png"


def test_tilt_azimuth_zero_is_toward_the_vertical():
    """At azimuth 0 a light's direction d tilts in the plane of d and the world z (for d within
    ~64° of horizontal: |d_z| < 0.9), else in the plane of d and x; at azimuth 90° across it."""
    from labarm.campaign.spec import _tilt_dir

    # (0.3, 0.2, −1) is 70° below the horizontal (|d_z| = 0.94): the x reference, like the vertical
    for d, ref in (((0.3, 0.2, -1.0), (1.0, 0.0, 0.0)), ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0)), ((1.0, 0.0, -0.3), (0.0, 0.0, 1.0)),
                   ((0.6, 0.2, -1.0), (0.0, 0.0, 1.0))):
        n = np.cross(d, ref)
        n /= np.linalg.norm(n)
        t0 = np.array(_tilt_dir(d, math.radians(12), 0.0))
        t90 = np.array(_tilt_dir(d, math.radians(12), math.radians(90)))
        u = np.asarray(d) / np.linalg.norm(d)
        assert abs(t0 @ n) < 1e-12  # in span(d, ref)
        assert math.degrees(math.acos(min(1.0, t0 @ u))) == pytest.approx(12.0, abs=1e-9)
        assert abs(abs(t90 @ n) - math.sin(math.radians(12))) < 1e-12  # across it
        assert np.linalg.norm(t0) == pytest.approx(1.0, abs=1e-15)


def test_objects_held_by_pocket_edges():
    """Inside means the centre within the pocket's inner size and between 5 mm below the pocket
    floor and 0.3 m above it; checked just inside and just outside each limit."""
    from labarm.campaign.spec import objects_held_by
    from labarm.lie import make_transform
    from labarm.scenario import DEFAULT_SCENARIO_PATH, Pose, load_scenario

    scn = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware.toml")
    rack = scn.fixture("vial_rack_a")
    vial = scn.object("vial")
    slot = dict(rack.slots())["vial_rack_a_A1"]
    px, py = rack.pocket_m

    def at(x, y, z):  # the vial (turned as it is) with its centre at (x, y, z) in the slot frame
        T_center = vial.pose.matrix @ vial.T_obj_center
        T_center = make_transform(T_center[:3, :3], (slot @ np.array([x, y, z, 1.0]))[:3])
        return scn.with_object("vial", pose=Pose.from_matrix(T_center @ np.linalg.inv(vial.T_obj_center)))

    for (x, y, z), inside in (((0.49 * px, 0, 0.04), True), ((0.51 * px, 0, 0.04), False), ((0, 0.49 * py, 0.04), True),
                              ((0, 0.51 * py, 0.04), False), ((0, -0.49 * py, 0.04), True), ((-0.51 * px, 0, 0.04), False),
                              ((0.4 * px, 0, 0.04), True), ((0, 0.4 * py, 0.04), True), ((0, 0, -0.0049), True), ((0, 0, -0.0051), False),
                              ((0, 0, 0.2999), True), ((0, 0, 0.3001), False), ((0, 1.9 * py, 0.04), False)):
        got = [o.name for o in objects_held_by(at(x, y, z), rack)]
        assert got == (["vial"] if inside else []), (x / px, y / py, z)


def test_find_spec_and_check_spec_messages_with_several_names(tmp_path):
    from labarm.scenario import DEFAULT_SCENARIO_PATH, Linear, load_scenario

    for missing in ("missing.toml", "missing.yaml", "missing.yml"):
        with pytest.raises(CampaignError, match=rf"^randomisation spec '{missing}': no such file; shipped: "):
            find_spec(missing)
    lab = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware.toml")
    with pytest.raises(CampaignError) as e:
        check_spec(spec_from_dict({"objects": {"cup": {"dx_m": 0.01}}}), lab)
    assert str(e.value) == "objects.cup: unknown object in scenario 'labware'; known: reagent_bottle, vial, microplate"
    track = load_scenario(DEFAULT_SCENARIO_PATH.parent / "tracking.yaml")
    name = track.objects[0].name
    with pytest.raises(CampaignError) as e:
        check_spec(spec_from_dict({"objects": {name: {"speed_mps": 0.01}}}), track)
    assert str(e.value).endswith(f"(it has {type(track.object(name).motion).__name__})")
    lin = track.with_object(name, motion=Linear(velocity_mps=(0.01, 0.0, 0.0), duration_s=2.0))
    check_spec(spec_from_dict({"objects": {name: {"speed_mps": 0.01}}}), lin)  # a Linear motion: accepted

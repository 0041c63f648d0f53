"""Randomisation specs: what varies between the trials of a campaign, and the pure sampler.

A spec is data (TOML or YAML, docs/campaigns.md). A *range* is ``[low, high]`` (uniform) or
one number (fixed). :func:`sample` is a pure function ``(spec, seed) → params``: a plain,
JSON-able dict (what a result row stores), and :func:`apply` turns it into the trial's
scenario and the keyword arguments of :meth:`labarm.cell.SimCell.from_scenario`. Both are
deterministic, so a seed alone reproduces a trial on any executor.

    spec = load_spec("place_book")             # shipped in labarm/campaign/library, or a path
    params = sample(spec, seed=7)
    scenario, cell_kw = apply(scenario, params, seed=7)
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labarm.errors import CampaignError
from labarm.scenario import Linear, Pose, Texture

__all__ = ["Range", "ObjectVariation", "FixtureVariation", "OcclusionVariation", "RandomizationSpec", "spec_from_dict", "load_spec", "find_spec", "shipped_specs",
           "check_spec", "sample", "apply", "LIBRARY"]

LIBRARY = Path(__file__).parent / "library"


@dataclass(frozen=True)
class Range:
    """Uniform on [low, high] (low == high: fixed)."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.low) if self.low == self.high else float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class ObjectVariation:
    """Offsets of one object from its scenario pose: ``dx_m`` / ``dy_m`` / ``dz_m`` (world
    axes [m]), ``dyaw_deg`` (about the world z axis through the object's origin), ``speed_mps``
    (speed of its scenario Linear motion, direction kept), ``textures`` (one drawn per trial)."""

    name: str
    dx_m: Range | None = None
    dy_m: Range | None = None
    dz_m: Range | None = None
    dyaw_deg: Range | None = None
    speed_mps: Range | None = None
    textures: tuple[str, ...] = ()


@dataclass(frozen=True)
class FixtureVariation:
    """Offsets of one rack or nest from its scenario pose: ``dx_m`` / ``dy_m`` (world axes [m]),
    ``dyaw_deg`` (about the world z axis through its origin); its slots and the objects standing
    in its pockets (:func:`objects_held_by`) move with it."""

    name: str
    dx_m: Range | None = None
    dy_m: Range | None = None
    dyaw_deg: Range | None = None


@dataclass(frozen=True)
class OcclusionVariation:
    """With probability ``probability`` the lens of ``camera`` is covered once for
    ``duration_s``, starting at a time drawn from ``start_s`` (robot time [s])."""

    camera: str
    probability: float
    start_s: Range
    duration_s: Range


@dataclass(frozen=True)
class RandomizationSpec:
    """What varies between trials (see the module docstring); ``None`` = not varied."""

    name: str = "spec"
    objects: tuple[ObjectVariation, ...] = ()
    fixtures: tuple[FixtureVariation, ...] = ()
    light_intensity: Range | None = None   # factor on every light's diffuse (clipped to [0, 1])
    light_tilt_deg: Range | None = None    # every light's direction tilted by this angle, random azimuth
    depth_noise_k: Range | None = None     # every camera's depth noise std = k·z² [m]
    vision_latency_s: Range | None = None
    drop_rate: Range | None = None
    occlusions: tuple[OcclusionVariation, ...] = ()
    source: Path | None = field(default=None, compare=False)


# -- parsing ------------------------------------------------------------------------------------


def _finite(x) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(float(x))


def _table(data, where: str, allowed: tuple[str, ...]) -> dict:
    if not isinstance(data, Mapping):
        raise CampaignError(f"{where or 'spec'}: expected a table/mapping, got {type(data).__name__}")
    extra = sorted(set(data) - set(allowed))
    if extra:
        raise CampaignError(f"{where + '.' if where else ''}{extra[0]}: unknown key; allowed here: {', '.join(allowed)}")
    return dict(data)


def _range(v, where: str, lo: float = -math.inf, hi: float = math.inf, unit: str = "") -> Range:
    if _finite(v):
        a = b = float(v)
    elif isinstance(v, (list, tuple)) and len(v) == 2 and all(_finite(x) for x in v):
        a, b = float(v[0]), float(v[1])
        if a > b:
            raise CampaignError(f"{where}: low {a:g} exceeds high {b:g}; write [low, high]")
    else:
        raise CampaignError(f"{where}: expected [low, high] (two finite numbers) or one number, got {v!r}")
    if a < lo or b > hi:
        u = f" {unit}" if unit else ""
        raise CampaignError(f"{where}: [{a:g}, {b:g}]{u} is out of range; allowed: {lo:g} … {hi:g}{u}")
    return Range(a, b)


_OBJ_KEYS = ("dx_m", "dy_m", "dz_m", "dyaw_deg", "speed_mps", "textures")
_FIXTURE_KEYS = ("dx_m", "dy_m", "dyaw_deg")


def spec_from_dict(data: Mapping[str, Any], source: Path | None = None) -> RandomizationSpec:
    """A :class:`RandomizationSpec` from a parsed file; :class:`CampaignError` names the field."""
    d = _table(data, "", ("name", "objects", "fixtures", "lights", "cameras", "cell", "occlusions"))
    name = d.get("name", source.stem if source else "spec")
    if not isinstance(name, str) or not name:
        raise CampaignError(f"name: expected a non-empty string, got {name!r}")
    objs = []
    for oname, od in _table(d.get("objects", {}), "objects", tuple(d.get("objects", {}) or ())).items():
        w = f"objects.{oname}"
        od = _table(od, w, _OBJ_KEYS)
        tex = od.get("textures", ())
        if not isinstance(tex, (list, tuple)) or not all(isinstance(t, str) and t for t in tex) or ("textures" in od and not tex):
            raise CampaignError(f"{w}.textures: expected a non-empty list of texture names (\"builtin:…\" or paths), got {tex!r}")
        r = {k: _range(od[k], f"{w}.{k}", *((-180, 180, "deg") if k == "dyaw_deg" else (0, 10, "m/s") if k == "speed_mps" else (-1, 1, "m")))
             for k in _OBJ_KEYS[:5] if k in od}
        objs.append(ObjectVariation(oname, textures=tuple(tex), **r))
    fixtures = []
    for fname, fd in _table(d.get("fixtures", {}), "fixtures", tuple(d.get("fixtures", {}) or ())).items():
        w = f"fixtures.{fname}"
        fd = _table(fd, w, _FIXTURE_KEYS)
        fixtures.append(FixtureVariation(fname, **{k: _range(fd[k], f"{w}.{k}", *((-180, 180, "deg") if k == "dyaw_deg" else (-1, 1, "m"))) for k in _FIXTURE_KEYS if k in fd}))
    lt = _table(d.get("lights", {}), "lights", ("intensity", "tilt_deg"))
    cam = _table(d.get("cameras", {}), "cameras", ("depth_noise_k",))
    cell = _table(d.get("cell", {}), "cell", ("vision_latency_s", "drop_rate"))
    occ = []
    raw_occ = d.get("occlusions", [])
    if not isinstance(raw_occ, list):
        raise CampaignError(f"occlusions: expected a list of tables ([[occlusions]]), got {type(raw_occ).__name__}")
    for i, od in enumerate(raw_occ):
        w = f"occlusions[{i}]"
        od = _table(od, w, ("camera", "probability", "start_s", "duration_s"))
        for k in ("camera", "start_s", "duration_s"):
            if k not in od:
                raise CampaignError(f"{w}.{k}: required")
        if not isinstance(od["camera"], str):
            raise CampaignError(f"{w}.camera: expected a camera name, got {od['camera']!r}")
        p = od.get("probability", 1.0)
        if not _finite(p) or not 0 <= p <= 1:
            raise CampaignError(f"{w}.probability: expected a number in [0, 1], got {p!r}")
        occ.append(OcclusionVariation(od["camera"], float(p), _range(od["start_s"], f"{w}.start_s", 0, 1e4, "s"), _range(od["duration_s"], f"{w}.duration_s", 0, 1e4, "s")))

    def opt(t: dict, k: str, where: str, lo: float, hi: float, unit: str) -> Range | None:
        return _range(t[k], f"{where}.{k}", lo, hi, unit) if k in t else None

    return RandomizationSpec(
        name=name,
        objects=tuple(objs),
        fixtures=tuple(fixtures),
        light_intensity=opt(lt, "intensity", "lights", 0, 5, ""),
        light_tilt_deg=opt(lt, "tilt_deg", "lights", 0, 90, "deg"),
        depth_noise_k=opt(cam, "depth_noise_k", "cameras", 0, 0.1, "1/m"),
        vision_latency_s=opt(cell, "vision_latency_s", "cell", 0, 2, "s"),
        drop_rate=opt(cell, "drop_rate", "cell", 0, 0.95, ""),
        occlusions=tuple(occ),
        source=source,
    )


def load_spec(path: str | Path) -> RandomizationSpec:
    """Read a spec from a ``.toml``, ``.yaml`` or ``.yml`` file."""
    p = Path(path)
    if not p.is_file():
        raise CampaignError(f"randomisation spec {str(p)!r}: no such file; shipped: {', '.join(shipped_specs())}")
    text = p.read_text()
    if p.suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CampaignError(f"randomisation spec {p.name}: TOML syntax error: {exc}") from None
    elif p.suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            raise CampaignError(f"randomisation spec {p.name}: YAML syntax error: {exc}") from None
    else:
        raise CampaignError(f"randomisation spec: {p.name!r} has suffix {p.suffix!r}; expected .toml, .yaml or .yml")
    try:
        return spec_from_dict(data, source=p.resolve())
    except CampaignError as exc:
        raise CampaignError(f"randomisation spec {p.name}: {exc}") from None


def shipped_specs() -> list[str]:
    return sorted(p.stem for p in LIBRARY.glob("*.toml"))


def find_spec(name_or_path: str | Path) -> RandomizationSpec:
    """A shipped spec by name (labarm/campaign/library/<name>.toml) or a file."""
    p = Path(name_or_path)
    if p.suffix in (".toml", ".yaml", ".yml") or p.exists():
        return load_spec(p)
    if str(name_or_path) in shipped_specs():
        return load_spec(LIBRARY / f"{name_or_path}.toml")
    raise CampaignError(f"randomisation spec {str(name_or_path)!r}: neither a file nor a shipped spec; shipped: {', '.join(shipped_specs())}")


def check_spec(spec: RandomizationSpec, scenario) -> None:
    """Every object and camera the spec names exists in ``scenario``; an object given a
    ``speed_mps`` has a Linear motion there."""

    names = list(scenario.object_names)
    for o in spec.objects:
        if o.name not in names:
            raise CampaignError(f"objects.{o.name}: unknown object in scenario {scenario.name!r}; known: {', '.join(names)}")
        motion = scenario.object(o.name).motion
        if o.speed_mps is not None and not isinstance(motion, Linear):
            raise CampaignError(f"objects.{o.name}.speed_mps: the object has no Linear motion in scenario {scenario.name!r} (it has {type(motion).__name__ if motion else 'none'})")
    fixtures = [f.name for f in tuple(getattr(scenario, "racks", ())) + tuple(getattr(scenario, "nests", ()))]
    for fv in spec.fixtures:
        if fv.name not in fixtures:
            raise CampaignError(f"fixtures.{fv.name}: unknown rack or nest in scenario {scenario.name!r}; known: {', '.join(fixtures) or 'none'}")
    for i, oc in enumerate(spec.occlusions):
        if oc.camera not in scenario.camera_names:
            raise CampaignError(f"occlusions[{i}].camera: unknown camera {oc.camera!r}; known: {', '.join(scenario.camera_names)}")


# -- sampling -----------------------------------------------------------------------------------


def sample(spec: RandomizationSpec, seed: int) -> dict:
    """The parameters of trial ``seed``: a pure function of (spec, seed), a JSON-able dict
    with only the varied quantities (``objects.<name>.{dx_m, …, texture}``,
    ``fixtures.<name>.{dx_m, dy_m, dyaw_deg}``, ``light_intensity``,
    ``light_tilt_deg`` / ``light_azimuth_deg``, ``depth_noise_k``, ``vision_latency_s``,
    ``drop_rate``, ``occlusions`` {camera: [[start, end]]})."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise CampaignError(f"seed: expected an integer ≥ 0, got {seed!r}")
    # draws happen in a fixed order whatever is varied, so adding a field to a spec does not
    # reshuffle the others: one child stream per quantity
    out: dict[str, Any] = {}

    def rng(*key: str) -> np.random.Generator:
        return np.random.default_rng([int(seed), 0x1ABA, *(int.from_bytes(k.encode()[:8].ljust(8, b"\0"), "little") for k in key)])

    objs = {}
    for o in spec.objects:
        d = {}
        for k in ("dx_m", "dy_m", "dz_m", "dyaw_deg", "speed_mps"):
            r = getattr(o, k)
            if r is not None:
                d[k] = r.draw(rng("obj", o.name, k))
        if o.textures:
            d["texture"] = o.textures[int(rng("obj", o.name, "texture").integers(len(o.textures)))]
        objs[o.name] = d
    if objs:
        out["objects"] = objs
    fixtures = {fv.name: {k: getattr(fv, k).draw(rng("fixture", fv.name, k)) for k in _FIXTURE_KEYS if getattr(fv, k) is not None} for fv in spec.fixtures}
    if fixtures:
        out["fixtures"] = fixtures
    if spec.light_intensity is not None:
        out["light_intensity"] = spec.light_intensity.draw(rng("light_intensity"))
    if spec.light_tilt_deg is not None:
        out["light_tilt_deg"] = spec.light_tilt_deg.draw(rng("light_tilt"))
        out["light_azimuth_deg"] = float(rng("light_azimuth").uniform(-180.0, 180.0))
    for k in ("depth_noise_k", "vision_latency_s", "drop_rate"):
        r = getattr(spec, k)
        if r is not None:
            out[k] = r.draw(rng(k))
    occ: dict[str, list] = {}
    for i, oc in enumerate(spec.occlusions):
        g = rng("occlusion", str(i))
        if g.random() < oc.probability:
            t0 = oc.start_s.draw(g)
            occ.setdefault(oc.camera, []).append([t0, t0 + oc.duration_s.draw(g)])
    if occ:
        out["occlusions"] = occ
    return out


def _rodrigues(axis, angle: float) -> np.ndarray:
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def apply(scenario, params: Mapping[str, Any], seed: int = 0):
    """``(scenario, cell_kwargs)`` of a trial: ``scenario`` with the sampled variation, and
    the keyword arguments of :meth:`SimCell.from_scenario` (``vision_latency_s``,
    ``drop_rate``, ``occlusions``, ``rng`` seeded by ``seed``)."""

    scn = scenario
    for name, d in params.get("objects", {}).items():
        o = scn.object(name)
        changes = {}
        if any(k in d for k in ("dx_m", "dy_m", "dz_m", "dyaw_deg")):
            changes["pose"] = Pose.from_matrix(_moved(o.pose.matrix, d))
        if "speed_mps" in d and isinstance(o.motion, Linear):
            v = np.asarray(o.motion.velocity_mps, float)
            n = float(np.linalg.norm(v))
            if n > 0:
                changes["motion"] = dataclasses.replace(o.motion, velocity_mps=tuple(float(x) for x in v / n * d["speed_mps"]))
        if "texture" in d:
            src = d["texture"]
            changes["texture"] = Texture(src) if src.startswith("builtin:") else Texture(src, path=Path(src).resolve())
        scn = scn.with_object(name, **changes)
    for name, d in params.get("fixtures", {}).items():
        f = scn.fixture(name)  # moved in the simulator; the world model still believes the layout
        T_new = _moved(f.pose.matrix, d)
        D = T_new @ np.linalg.inv(f.pose.matrix)
        held = objects_held_by(scn, f)  # a vial in its pocket moves with its rack
        scn = scn.with_fixture(name, pose=Pose.from_matrix(T_new), layout_pose=f.layout_pose or f.pose)
        for o in held:
            scn = scn.with_object(o.name, pose=Pose.from_matrix(D @ o.pose.matrix))
    if "light_intensity" in params or "light_tilt_deg" in params:
        f = params.get("light_intensity", 1.0)
        tilt = math.radians(params.get("light_tilt_deg", 0.0))
        az = math.radians(params.get("light_azimuth_deg", 0.0))
        lights = []
        for lt in scn.lights:
            diffuse = tuple(float(min(1.0, max(0.0, c * f))) for c in lt.diffuse)
            direction = _tilt_dir(lt.dir, tilt, az) if tilt else lt.dir
            lights.append(dataclasses.replace(lt, diffuse=diffuse, dir=direction))
        scn = scn.replace(lights=tuple(lights))
    if "depth_noise_k" in params:
        scn = scn.replace(cameras=tuple(dataclasses.replace(c, depth_noise_k=float(params["depth_noise_k"])) for c in scn.cameras))
    kw: dict[str, Any] = {"rng": np.random.default_rng([int(seed), 0xCE11])}
    if "vision_latency_s" in params:
        kw["vision_latency_s"] = float(params["vision_latency_s"])
    if "drop_rate" in params:
        kw["drop_rate"] = float(params["drop_rate"])
    if "occlusions" in params:
        kw["occlusions"] = {c: [tuple(s) for s in spans] for c, spans in params["occlusions"].items()}
    return scn, kw


def objects_held_by(scenario, fixture) -> list:
    """The scenario's objects standing in ``fixture`` (a rack or a nest): those whose geometric
    centre lies over one of its stations (a rack's slots, the nest's seat: the loader gives each
    the pocket's inner size) and no more than 5 mm below the pocket's floor or 0.3 m above it."""
    seats = [(st.pose.matrix, st.size) for st in scenario.stations if st.parent == fixture.name]
    out = []
    for o in scenario.objects:
        c = (o.pose.matrix @ o.T_obj_center)[:3, 3]
        for T, (px, py) in seats:
            p = np.linalg.solve(T[:3, :3], c - T[:3, 3])
            if abs(p[0]) <= px / 2 and abs(p[1]) <= py / 2 and -0.005 <= p[2] <= 0.3:
                out.append(o)
                break
    return out


def _moved(T, d: Mapping[str, float]) -> np.ndarray:
    """``T`` (world) turned by ``dyaw_deg`` about the world vertical through its origin and
    shifted by ``dx_m`` / ``dy_m`` / ``dz_m``."""
    T = np.array(T, float)
    T2 = np.eye(4)
    T2[:3, :3] = _rodrigues([0.0, 0.0, 1.0], math.radians(d.get("dyaw_deg", 0.0))) @ T[:3, :3]
    T2[:3, 3] = T[:3, 3] + [d.get("dx_m", 0.0), d.get("dy_m", 0.0), d.get("dz_m", 0.0)]
    return T2


def _tilt_dir(d, tilt_rad: float, azimuth_rad: float) -> tuple[float, float, float]:
    """``d`` turned by ``tilt_rad`` away from itself, toward the azimuth ``azimuth_rad``
    around it (a cone of half-angle tilt)."""
    d = np.asarray(d, float)
    d = d / np.linalg.norm(d)
    a = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    a = _rodrigues(d, azimuth_rad) @ a
    return tuple(float(x) for x in _rodrigues(a, tilt_rad) @ d)

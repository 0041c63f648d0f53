"""``labarm bench sim``: speed of the MuJoCo world on this machine.

Measured in one run, side by side with plain MuJoCo on the same compiled model (the anchor):

* physics: steps per second of ``mujoco.mj_step`` (batched ``nstep``) vs ``LabSim.step`` at
  a 2 ms control period (servo reference, gripper rate limit) and with a scripted moving
  object (mocap updated every physics step);
* rendering: RGB-D frames per second at the camera's resolution (default 640×480) —
  ``LabSim.render`` (one pass, colour and depth read together) vs ``mujoco.Renderer`` (an RGB
  pass plus a depth pass, the documented way);
* the demo's budget: one simulated second at 500 Hz control with 15 rendered RGB-D frames
  (the paper's ~13–15 FPS camera), as wall time and real-time factor.

Timings are medians over repeats (the machine is shared); ratios compare within the run.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np


def add_arguments(p) -> None:
    p.add_argument("--camera", default="scene", help="camera to render (default: scene)")
    p.add_argument("--frames", type=int, default=30, help="frames per rendering measurement (default 30)")
    p.add_argument("--steps", type=int, default=2000, help="physics steps per stepping measurement (default 2000)")
    p.add_argument("--repeats", type=int, default=3, help="repeats; medians are reported (default 3)")
    p.add_argument("--fps", type=float, default=15.0, help="camera rate of the demo-budget run (default 15)")
    p.add_argument("--scenario", default=None, help="scenario file (default: the shipped scene)")
    p.add_argument("--picture", default=None, metavar="PNG", help="also write a picture of the world (overview, scene RGB + depth, wrist RGB) to this file")
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")


def write_picture(path, scenario=None) -> None:
    """A 2×2 picture of the world at its home posture: overview, scene camera RGB and depth
    (0.3–2.5 m, turbo colour map, black = no return), wrist camera RGB; 1280×960 PNG."""
    import cv2

    from labarm.sim import LabSim

    with LabSim(scenario) as sim:
        sim.reset()
        over = sim.render_view(640, 480)
        rgb, depth = sim.render("scene")
        wrist, _ = sim.render("wrist", depth=False)
    d8 = np.clip((depth - 0.3) / (2.5 - 0.3) * 255, 0, 255).astype(np.uint8)
    dcol = cv2.applyColorMap(d8, cv2.COLORMAP_TURBO)[:, :, ::-1].copy()
    dcol[depth == 0] = 0
    tiles = [cv2.resize(t, (640, 480), interpolation=cv2.INTER_AREA) for t in (over, rgb, dcol, wrist)]
    for t, label in zip(tiles, ("overview", "scene camera RGB", "scene camera depth 0.3-2.5 m", "wrist camera RGB (home)")):
        cv2.putText(t, label, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
    img = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
    if not cv2.imwrite(str(path), img[:, :, ::-1]):
        from labarm.errors import InputError

        raise InputError(f"--picture: cannot write {str(path)!r}")


def _say(msg: str) -> None:
    print(f"[bench sim] {msg}", file=sys.stderr, flush=True)


def _median_time(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def measure(scenario=None, camera: str = "scene", frames: int = 30, steps: int = 2000, repeats: int = 3, fps: float = 15.0, progress=None) -> dict:
    """Run the measurements; returns a dict of figures (see module docstring)."""
    from labarm.scenario import Linear
    from labarm.sim import GL_BACKEND, LabSim
    from labarm.sim._backend import mujoco  # the anchor, through the one package that imports it

    say = progress or (lambda m: None)
    say(f"building the world (GL backend: {GL_BACKEND})")
    t0 = time.perf_counter()
    sim = LabSim(scenario)
    build_s = time.perf_counter() - t0
    spec = sim.camera_spec(camera)
    out: dict = {"gl_backend": GL_BACKEND, "mujoco": mujoco.__version__, "camera": camera, "resolution": [spec.width, spec.height], "build_s": build_s, "physics_dt_s": sim.physics_dt_s}

    # -- physics -------------------------------------------------------------------------
    say(f"physics: {steps} steps × {repeats}")
    m, d = sim.model, sim.data
    sim.reset()
    t_raw = _median_time(lambda: mujoco.mj_step(m, d, steps), repeats)
    q = sim.q_home

    def lab_steps():
        for _ in range(steps):
            sim.step(q, gripper_width_m=0.05, duration_s=sim.physics_dt_s)

    sim.reset()
    t_lab = _median_time(lab_steps, repeats)
    moving = sim.object_names[0] if sim.object_names else None
    t_mov = float("nan")
    if moving is not None:
        sim.reset()
        sim.set_motion(moving, Linear((0.0, 0.01, 0.0)))
        t_mov = _median_time(lab_steps, repeats)
    out["physics"] = {
        "mujoco_mj_step_per_s": steps / t_raw,
        "labsim_step_per_s": steps / t_lab,
        "labsim_step_moving_object_per_s": steps / t_mov,
        "realtime_factor_physics_only": steps * sim.physics_dt_s / t_lab,
    }

    # -- rendering -----------------------------------------------------------------------
    sim.reset()
    say(f"rendering: {frames} RGB-D frames at {spec.width}×{spec.height} × {repeats}")
    sim.render(camera)  # warm up (GL context, textures)

    def lab_frames():
        for _ in range(frames):
            sim.render(camera)

    def lab_rgb():
        for _ in range(frames):
            sim.render(camera, depth=False)

    r = mujoco.Renderer(m, height=spec.height, width=spec.width)
    cid = m.camera(f"cam_{camera}").id

    def ref_frames():
        for _ in range(frames):
            r.update_scene(d, camera=cid)
            r.render()
            r.enable_depth_rendering()
            r.update_scene(d, camera=cid)
            r.render()
            r.disable_depth_rendering()

    ref_frames()
    t_lab_f = _median_time(lab_frames, repeats)
    t_rgb_f = _median_time(lab_rgb, repeats)
    t_ref_f = _median_time(ref_frames, repeats)
    r.close()
    out["render"] = {
        "labsim_rgbd_fps": frames / t_lab_f,
        "labsim_rgb_fps": frames / t_rgb_f,
        "mujoco_renderer_rgb_plus_depth_fps": frames / t_ref_f,
        "labsim_rgbd_ms": 1e3 * t_lab_f / frames,
    }

    # -- the demo's budget: 1 simulated s, 500 Hz control, `fps` frames --------------------
    say(f"demo budget: 1 simulated second, 500 Hz control, {fps:g} frames/s")
    ctrl_dt = 0.002
    n_ctrl = int(round(1.0 / ctrl_dt))

    def demo_second():
        sim.reset()
        t_phys = t_rend = 0.0
        frames_done = 0
        for i in range(n_ctrl):
            a = time.perf_counter()
            sim.step(q, duration_s=ctrl_dt)
            b = time.perf_counter()
            t_phys += b - a
            if i * ctrl_dt >= frames_done / fps - 1e-9:  # frames at t = 0, 1/fps, 2/fps, … < 1 s
                sim.render(camera)
                frames_done += 1
                t_rend += time.perf_counter() - b
        return t_phys, t_rend, frames_done

    runs = [demo_second() for _ in range(repeats)]
    t_phys = statistics.median(x[0] for x in runs)
    t_rend = statistics.median(x[1] for x in runs)
    n_frames = runs[0][2]
    out["demo_budget"] = {
        "frames_per_sim_s": n_frames,
        "wall_s_per_sim_s": t_phys + t_rend,
        "physics_wall_s": t_phys,
        "render_wall_s": t_rend,
        "realtime_factor": 1.0 / (t_phys + t_rend),
        # frames per simulated second that fit in real time once physics is paid for
        "max_fps_at_realtime": (1.0 - t_phys) / (t_rend / n_frames) if t_phys < 1.0 else 0.0,
    }
    sim.close()
    return out


def _table(res: dict) -> str:
    p, r, b = res["physics"], res["render"], res["demo_budget"]
    w, h = res["resolution"]
    rows = [
        ("physics", "mujoco.mj_step (nstep batch)", f"{p['mujoco_mj_step_per_s']:,.0f} steps/s", "1.00"),
        ("physics", "LabSim.step, 2 ms period", f"{p['labsim_step_per_s']:,.0f} steps/s", f"{p['labsim_step_per_s'] / p['mujoco_mj_step_per_s']:.2f}"),
        ("physics", "LabSim.step, moving object", f"{p['labsim_step_moving_object_per_s']:,.0f} steps/s", f"{p['labsim_step_moving_object_per_s'] / p['mujoco_mj_step_per_s']:.2f}"),
        ("render", f"mujoco.Renderer RGB + depth pass {w}×{h}", f"{r['mujoco_renderer_rgb_plus_depth_fps']:.1f} frames/s", "1.00"),
        ("render", f"LabSim.render RGB-D {w}×{h}", f"{r['labsim_rgbd_fps']:.1f} frames/s", f"{r['labsim_rgbd_fps'] / r['mujoco_renderer_rgb_plus_depth_fps']:.2f}"),
        ("render", "LabSim.render RGB only", f"{r['labsim_rgb_fps']:.1f} frames/s", f"{r['labsim_rgb_fps'] / r['mujoco_renderer_rgb_plus_depth_fps']:.2f}"),
        ("demo", f"1 sim-s: 500 steps + {b['frames_per_sim_s']} RGB-D frames", f"{b['wall_s_per_sim_s']:.2f} wall-s (physics {b['physics_wall_s']:.2f}, render {b['render_wall_s']:.2f})", f"RTF {b['realtime_factor']:.2f}"),
        ("demo", "RGB-D frames/sim-s at real time", f"{b['max_fps_at_realtime']:.1f}", ""),
    ]
    head = ("part", "what", "figure", "ratio vs anchor")
    widths = [max(len(x[i]) for x in rows + [head]) for i in range(4)]
    lines = ["  ".join(s.ljust(wd) for s, wd in zip(head, widths)), "  ".join("-" * wd for wd in widths)]
    lines += ["  ".join(s.ljust(wd) for s, wd in zip(row, widths)) for row in rows]
    lines.append(f"(MuJoCo {res['mujoco']}, GL backend {res['gl_backend']}, camera {res['camera']!r}, world built in {res['build_s']:.2f} s; medians)")
    return "\n".join(lines)


def run(args) -> int:
    from labarm.errors import InputError

    for name in ("frames", "steps", "repeats"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name}: expected a positive integer, got {getattr(args, name)}")
    if not args.fps > 0:
        raise InputError(f"--fps: expected a positive rate, got {args.fps}")
    res = measure(args.scenario, args.camera, args.frames, args.steps, args.repeats, args.fps, progress=_say)
    if args.picture:
        _say(f"writing the picture {args.picture}")
        write_picture(args.picture, args.scenario)
        res["picture"] = str(args.picture)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(_table(res))
    return 0

"""Skills on a simulated cell: find the book, pick it, put it at a station, go home.

    .venv/bin/python examples/pick_and_place.py

Every skill returns a typed result (``status``, ``reason``, ``ok`` and its figures); the
simulator's ground truth (``cell.truth``) is read only to check the outcome.
"""

import numpy as np

from labarm import lie, skills
from labarm.cell import SimCell

rng = np.random.default_rng(0)
cell = SimCell.from_scenario(quick=True)  # the default lab scene, half-resolution cameras

seen = skills.locate(cell, "book", camera="scene")  # N consistent detections, with age and confidence
err_mm = 1e3 * np.linalg.norm(seen.T_base_obj[:3, 3] - cell.truth.T_base_obj("book")[:3, 3])
print(f"locate: {seen.status.name}, {seen.reason}; {err_mm:.1f} mm from the truth")

for step in (
    lambda: skills.approach(cell, "book", seen, rng=rng),  # RRT* to 15 cm face to face
    lambda: skills.track(cell, "book", until_settled=True),  # PBVS with the wrist camera
    lambda: skills.grasp(cell, "book", rng=rng),  # refused unless the pose is fresh and confirmed
    lambda: skills.lift(cell, 0.08),
    lambda: skills.place(cell, "drop_zone", rng=rng),  # a station of the scenario
    lambda: skills.home(cell, rng=rng),
):
    result = step()
    print(f"{type(result).__name__}: {result.status.name}, {result.reason}")
    if not result.ok:
        break

T_goal = cell.world.station_goal("drop_zone", "book")
dp_mm, dr_deg = 1e3 * np.linalg.norm(cell.truth.T_base_obj("book")[:3, 3] - T_goal[:3, 3]), np.degrees(
    np.linalg.norm(lie.so3_log(T_goal[:3, :3].T @ cell.truth.T_base_obj("book")[:3, :3]))
)
limits = cell.robot.limit_check()
print(f"placed {dp_mm:.2f} mm / {dr_deg:.3f}° from the station; held: {cell.truth.is_grasped('book')}; "
      f"commands within the limits: {limits['ok']} (jerk {limits['max_jerk_fraction']:.2f} of it)")
cell.sim.close()

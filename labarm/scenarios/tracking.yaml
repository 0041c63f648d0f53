# labarm scenario (YAML): the default lab with the book carried by an invisible hand in front
# of the robot, moving on a slow circle in the plane of its cover (the paper's tracking
# experiment, §5: "the manipulator follows the book's movement").
# Same conventions as default.toml: metres, *_deg in degrees, object frame = cover centre,
# x right, y up, z out of the cover; cameras in the OpenCV optical frame.
name: tracking
physics: {timestep_s: 0.002}
robot:
  base_xyz: [0.0, 0.0, 0.955]
  home_q_deg: [0.0, 16.0, 0.0, -76.0, 0.0, 72.0, 0.0]
  gripper_width_m: 0.05
  pedestal: {size: [0.80, 0.56, 0.45], offset_xy: [-0.15, 0.0], column_size: [0.26, 0.26]}
bench: {center_xy: [0.97, 0.0], size: [0.70, 1.60], height: 0.80}
objects:
  - name: book
    kind: book
    shape: box
    size: [0.15, 0.21, 0.03]
    xyz: [0.78, 0.0, 0.96]            # held 5.5 cm above the bench
    rpy_deg: [90.0, 0.0, -90.0]
    texture: "builtin:book_cover"
    mass_kg: 0.45
    rgba: [0.93, 0.92, 0.86, 1.0]
    motion: {type: circular, radius_m: 0.04, period_s: 12.0, axis: [1.0, 0.0, 0.0]}
cameras:
  - {name: scene, mount: world, xyz: [0.15, -0.40, 1.30], look_at: [0.78, 0.0, 0.93], fx: 615.0, fy: 615.0}
  - {name: wrist, mount: flange, xyz: [0.07, 0.0, 0.115], rpy_deg: [0.0, -10.0, 0.0], fx: 340.0, fy: 340.0, depth_min_m: 0.07, depth_max_m: 4.0, body_size: [0.04, 0.03, 0.02]}
lights:
  - {name: sun, directional: true, dir: [0.3, 0.2, -1.0], diffuse: [0.55, 0.55, 0.55], ambient: [0.25, 0.25, 0.25]}
  - {name: ceiling, pos: [0.6, 0.0, 2.6], dir: [0.0, 0.0, -1.0], diffuse: [0.45, 0.45, 0.45]}

# Tight peg-in-hole task (0.25 mm radial clearance, issue 12): cylinder peg 40 mm into a
# 40.5 mm hole. Vision only: no chamfer, no force control.
name: cylinder_tight_0p25
description: >-
  Insert the green cylinder peg held by the gripper into the hole of the red cylinder fixture
  on the table without touching the fixture walls before insertion.
peg:
  shape: cylinder
  size_m: 0.040          # diameter (cylinder) or side length [m]
  length_m: 0.08
  rgba: [0.1, 0.75, 0.15, 1.0]
hole:
  shape: cylinder
  size_m: 0.0405   # 0.25 mm radial clearance
  length_m: 0.045     # hole depth [m]
  rgba: [0.8, 0.1, 0.1, 1.0]
params:
  delta: 100          # approach: peg this many px above the hole [px]
  lateral: 50         # approach: max horizontal offset [px]
  hover: 30           # alignment: target offset above the hole point [px]
phases:
  - name: approach
    kind: approach
    from_selector: true
    template: "|u_peg - u_hole| < lateral and v_peg < v_hole - delta"
    tolerance_px: 3.0   # a waypoint: close enough, then on to the alignment target
    dwell_s: 0.1
  - name: alignment
    kind: alignment
    from_selector: true
    template: "u_peg = u_hole and v_peg = v_hole - hover"
  - name: insertion
    kind: insertion
    relation: "|u_peg - u_hole| < 3"
  - name: release
    kind: release
perception:
  segmenter: hsv             # hsv (colour thresholds) | unet (the shipped learned model)
controller:
  gain: 2.0             # [1/s]: image error decays as exp(-2 t) (speed bounds permitting)
  # descend 35 mm below the rim (the hole is 45 mm deep), then release: the peg never
  # presses on the hole's floor
  insertion_depth_m: 0.035
  insertion_reference: rim
  insertion_speed_m_s: 0.02
scene:
  # 72 wall boxes: the 72-gon's corners are 0.0195 mm outside the round bore (24: 0.18 mm)
  cylinder_segments: 72
  # the paper's three trials: hole position on the table and the start configuration
  # (UR joint values, as on the teach pendant) with the peg 14-15 cm away, beside/behind the hole
  trials:
    - name: trial-1
      hole_xy_m: [0.10, -0.32]
      q0_rad: [1.7868, -1.4106, 1.529, -1.6892, -1.5708, 0.216]
    - name: trial-2
      hole_xy_m: [0.06, -0.30]
      q0_rad: [0.9567, -1.8125, 1.9594, -1.7178, -1.5708, -0.6141]
    - name: trial-3
      hole_xy_m: [0.14, -0.35]
      q0_rad: [1.4482, -1.7875, 1.8466, -1.63, -1.5708, -0.1226]

# Eye-in-hand image-moment servoing of a keyed refuelling port (the second source paper):
# the wrist camera is brought 15 cm above the port, its optical axis along the port's axis,
# by IBVS on the moments (x_n, y_n, a_n, alpha) of the port's top face (steel ring + the
# flap's hinge block) and on the panel plane's tilt from the depth image.
mode: eye_in_hand
name: refuel_port
description: >-
  Bring the wrist camera 15 cm above the keyed refuelling port on the car-body panel, the
  image of the port's top face matching the one taught at the desired pose.
port:
  ring_outer_radius_m: 0.020
  ring_inner_radius_m: 0.013
  keyed: true                 # the hinge block makes the yaw observable (alpha)
  hinge_inner_m: 0.022
  hinge_outer_m: 0.030
  hinge_half_width_m: 0.005
desired_distance_m: 0.15      # camera to the port's top face along its axis [m]
start:                        # drawn per seed around the desired pose
  lateral_m: 0.03
  depth_m: 0.05               # start 10-20 cm from the port
  yaw_deg: 20
  tilt_deg: 10
controller:
  gain: 1.5                   # [1/s]
  dof: 6dof                   # moments for (v, w_z), depth-plane tilt for (w_x, w_y)
  max_speed_m_s: 0.10
  joint_acceleration_rad_s2: 4.0  # each command within one tick's reach of the last (ramps a jump)
success:
  lateral_mm: 0.5
  depth_mm: 1.0
  yaw_deg: 0.5
  max_time_s: 10.0
perception:                   # the per-frame chain (docs/lighting.md)
  segmenter: threshold        # threshold | unet (needs qpservo/models/unet_port.onnx)
  features: mask              # mask | matched (the shape template matched to the mask)
scene:
  lighting: nominal           # a preset of sim/lighting.py (dark, occluder, ...), seeded by the episode

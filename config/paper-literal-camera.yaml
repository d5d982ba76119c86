# AvoHarvest: the default configuration with the paper's camera rotation read literally.
#
# Kept as the documented alternative of SPEC "Facts from the paper": eq. (3) gives
# R = Rot_x(15 deg) Rot_z(180 deg) from the RealSense optical frame (x right, y down,
# z forward) to the arm base frame. Read that way the camera looks along +z0 (down, away
# from where the arms reach), so it sees none of the task-feasible set and
# `avoharvest check-config config/paper-literal-camera.yaml` refuses it, naming
# camera.extrinsics.rotation. The figure that fixed the paper's axes is missing.
#
# Everything below the camera rotation is identical to config/default.yaml.
#
# Frames (see ../shared/SPEC.md, "Frames and clocks"):
#   arm base frame x0y0z0: midway between the arms' first joints, aligned with the UAV body
#   FRD frame (x forward = where both arms reach at zero joints, y right, z down).
#   Lengths in the robot model are millimetres (as the paper's DH tables); camera and
#   mounting translations are metres (as the paper's camera offset). Angles are degrees.
#
# The DH tables and joint limits are the paper's (Tables I and II, Section II-D).
# The chassis shapes, link radii and home poses are this project's estimates of the
# prototype (a DJI Matrice 350 with the dual-arm assembly below it): the paper gives no CAD.

arms:
  gripper:                      # 3 DoF; T = Trans_z(+l) A1 A2 A3, l = 116.76 mm
    base_mm: [0.0, 0.0, 116.76]
    links:                      # A = Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha)
      - { a_mm: 142.0, d_mm: 0.0,    alpha_deg: 0.0,   limits_deg: [-90, 90], radius_mm: 22 }
      - { a_mm: 111.0, d_mm: 0.0,    alpha_deg: -90.0, limits_deg: [-90, 90], radius_mm: 20 }
      - { a_mm: 200.0, d_mm: 15.975, alpha_deg: 0.0,   limits_deg: [-90, 90], radius_mm: 18 }
    end_effector_radius_mm: 55  # the iris hand engulfs a 7-11 cm fruit
    home_deg: [85, 90, 85]      # folded up and back on the right side, clear of the camera
  fixer:                        # 4 DoF; T = Trans_z(-l) A1 A2 A3 A4
    base_mm: [0.0, 0.0, -116.76]
    links:
      - { a_mm: 142.0, d_mm: 0.0, alpha_deg: -90.0, limits_deg: [-90, 90], radius_mm: 22 }
      - { a_mm: 111.0, d_mm: 0.0, alpha_deg: 90.0,  limits_deg: [-90, 90], radius_mm: 20 }
      - { a_mm: 80.0,  d_mm: 0.0, alpha_deg: -90.0, limits_deg: [-90, 90], radius_mm: 18 }
      - { a_mm: 122.0, d_mm: 0.0, alpha_deg: 0.0,   limits_deg: [-90, 90], radius_mm: 16 }
    end_effector_radius_mm: 30  # jaw around the peduncle
    home_deg: [-85, 0, -85, 0]  # folded back on the left side
  peduncle_offset_mm: 100       # peduncle grasp point above the fruit centre (paper)
  # The longest fruit (as measured) the gripper is sent for: the iris opens 110 mm
  # (2 x end_effector_radius_mm) and side-on a fruit must pass through it lengthwise, with
  # the aim's few millimetres of error on each side. Longer ones are skipped, and said so.
  fruit_max_mm: 100
  # Fixer redundancy (4 joints for a 3D point): maximise
  #   margin_weight * smallest joint-limit margin [rad] - approach_weight * |approach . up|
  # i.e. jaws that approach the hanging peduncle horizontally, far from the joint limits.
  fixer_approach_weight: 1.0
  fixer_margin_weight: 0.5
  fixer_yaw_samples: 61         # 3 deg steps over the first joint's range, then refined

chassis:                        # obstacles in the arm base frame (mm)
  shapes:
    - name: body                # centre frame, batteries and electronics of the UAV
      cuboid: { center_mm: [-40, 0, -330], half_extents_mm: [200, 150, 90] }
    - name: mounting_base       # 3D-printed column that carries both arms' first joints
      cuboid: { center_mm: [-60, 0, -40], half_extents_mm: [35, 50, 200] }
    - name: camera              # RealSense D435i, 90 x 25 x 25 mm, pitched 15 deg down
      cuboid: { center_mm: [-12, 86.53, 64.36], half_extents_mm: [12.5, 45, 12.5], rpy_deg: [0, -15, 0] }
    - name: gear_leg_front_left
      capsule: { a_mm: [60, -200, -240], b_mm: [90, -320, 300], radius_mm: 12 }
    - name: gear_leg_front_right
      capsule: { a_mm: [60, 200, -240], b_mm: [90, 320, 300], radius_mm: 12 }
    - name: gear_leg_rear_left
      capsule: { a_mm: [-200, -200, -240], b_mm: [-230, -320, 300], radius_mm: 12 }
    - name: gear_leg_rear_right
      capsule: { a_mm: [-200, 200, -240], b_mm: [-230, 320, 300], radius_mm: 12 }
    - name: gear_skid_left
      capsule: { a_mm: [-300, -320, 300], b_mm: [200, -320, 300], radius_mm: 12 }
    - name: gear_skid_right
      capsule: { a_mm: [-300, 320, 300], b_mm: [200, 320, 300], radius_mm: 12 }

camera:
  # RealSense D435 colour stream at 640x480 (depth aligned to colour): 55 x 43 deg.
  intrinsics: { width: 640, height: 480, fx: 615.0, fy: 615.0, cx: 320.0, cy: 240.0 }
  depth_range_m: [0.17, 2.0]    # D435 minimum range at 640x480; beyond 2 m depth is too noisy
  extrinsics:                   # optical frame (x right, y down, z forward) -> arm base
    translation_m: [0.0, 0.08653, 0.06436]     # the paper's v
    rotation:                   # the paper's eq. (3), literally
      - rot_x_deg: 15
      - rot_z_deg: 180

mounting:                       # arm base frame -> UAV body FRD (origin at the centre of mass)
  translation_m: [0.04, 0.0, 0.33]
  rotation: []

workspace:
  resolution_mm: 10
  min_visible_l: 0.5            # refuse a camera that sees less task-feasible volume than this

link:
  fc: tcpout:127.0.0.1:5760
  system_id: 1
  component_id: 191
  heartbeat_timeout_s: 3.0
  stream_rates_hz: { attitude: 50, local_position: 20, global_position: 5, sys_status: 2, extended_sys_state: 2 }
  setpoint_rate_hz: 10
  gcs_system_ids: [255]
  tlog_dir: logs
  params_file: avoharvest-params.yaml

servos:
  # The LX-16A bus adapter. In SITL, `avoharvest-sitl servos --link /tmp/avoharvest-servos`
  # serves emulated servos there; on the drone e.g. /dev/ttyUSB0.
  port: /tmp/avoharvest-servos
  baud: 115200
  # Which servo drives which joint. offset_deg: the servo's reading (deg from its centre) at
  # joint angle 0; reversed: the servo turns the joint's negative way (the tandem partner of
  # each base joint faces the other way). Limits in degrees; the arm joints' are the paper's
  # [-90, 90]. Ids and offsets are this project's assumptions: set the measured ones.
  map:
    gripper:
      joints:
        - { servos: [{ id: 1 }, { id: 2, reversed: true }], limits_deg: [-90, 90] }
        - { servos: [{ id: 3, offset_deg: 0 }], limits_deg: [-90, 90] }
        - { servos: [{ id: 4 }], limits_deg: [-90, 90] }
      fingers: { servos: [{ id: 5 }], limits_deg: [0, 90] }      # 0 = iris open
      wrist: { servos: [{ id: 6 }], limits_deg: [-110, 110] }    # twist that detaches the fruit
    fixer:
      joints:
        - { servos: [{ id: 11 }, { id: 12, reversed: true }], limits_deg: [-90, 90] }
        - { servos: [{ id: 13 }], limits_deg: [-90, 90] }
        - { servos: [{ id: 14 }], limits_deg: [-90, 90] }
        - { servos: [{ id: 15 }], limits_deg: [-90, 90] }
      jaw: { servos: [{ id: 16 }], limits_deg: [0, 60] }        # 0 = jaw open

harvest:
  planner:                      # where both arms stage for one fruit and how they get there
    # Joint speed limit. LX-16A: 60 deg in 0.16 s at 7.4 V, no load (333-375 deg/s); about
    # half of that for 7 V and the tandem base joints under load.
    joint_speed_deg_s: 180
    min_move_s: 0.3             # s, shortest move of a phase: short moves are stretched, not jerked
    standoff_mm: 60             # approach pose this far short of the staging point, then straight in
    min_standoff_mm: 20         # shortest stand-off accepted where the full one is out of reach
    inline_step_mm: 15          # IK samples along the straight-in move
    deposit_deg: [60, 0, 45]    # gripper joints where it drops the fruit; within arms.gripper limits
    sweep_step_mm: 48           # longest motion of one collision-checked interval before halving
    sweep_floor_mm: 0.5         # below this a touch of the inflated arm counts as a collision
    path_clearance_mm: 1.0      # kept between each arm and the chassis or the other arm on every path (servo resolution)
    # Scoring of staging candidates: clearance (up to clearance_cap_mm, more scores no
    # better), largest joint travel (per rad), the fixer's jaw axis off the horizontal.
    clearance_cap_mm: 40
    clearance_weight: 1.0
    travel_weight: 0.3
    horizontal_weight: 1.0
    candidates: 6               # fixer staging candidates evaluated in full per gripper branch
    # Out of reach: search this radius around the fruit for a place this deep in the
    # task-feasible set, and suggest a vehicle move of at most max_step_m (m) towards it.
    reposition_radius_mm: 600
    reposition_depth_mm: 40
    # Then moved, where it can be, this far inside where the full plan holds along each axis:
    # the hover wanders a few cm about its hold point (the map's depth does not see where an
    # approach pose runs out).
    hover_margin_mm: 20
    max_step_m: 1.0
    pauses:                     # s, nominal tool times: the cycle-time estimate only
      fixer_close_s: 0.3        # the jaw closes on the peduncle
      grasp_s: 1.0              # the iris closes and the wrist twists the fruit off
      fixer_open_s: 0.3         # the jaw opens
      release_s: 0.3            # the fingers open over the drop point
  sequence:                     # the harvest steps, each verified by read-back
    fix_delay_s: 0.2            # s, the fixer holds this long before the gripper moves in (paper)
    # Tool angles (deg, 0 = open), within the servo limits of servos.map: a hand closing on
    # a fruit or peduncle stops short of them.
    jaw_closed_deg: 50
    fingers_closed_deg: 80
    twist_deg: 100              # the wrist twist that detaches the fruit
    tool_time_ms: 300           # one tool motion
    close_accept: 0.5           # a closing tool counts as closed past this share of its stroke
    joint_tolerance_deg: 2.0    # an arm phase is reached when every joint is this close
    waypoint_tolerance_deg: 1.0 # inside a phase, the next segment waits for the arm to be this close to its waypoint
    tool_tolerance_deg: 3.0     # a tool step is reached this close to an opening or twist goal
    settle_s: 0.6               # s, allowed after a step's nominal end for its read-back to agree
    reach_wait_s: 3.0           # s, a refused correction is asked again this long (a hover wanders back)
    steady_wait_s: 3.0          # s, at most, for the hover to come within half of AVO_HOVER_TOL before the arms go out
    # Correct each arm's move in from the latest vehicle pose just before it moves in
    # (attitude and drift compensation); false only to measure what it gives.
    compensate: true

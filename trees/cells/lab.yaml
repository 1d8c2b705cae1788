# The paper's cell on real hardware. Addresses, serials and secrets are PLACEHOLDERS: replace them
# with the cell's own before `screwdrive doctor --cell trees/cells/lab.yaml`. Secrets come from the
# environment (password_env, token_env), never from this file. The geometry and calibration below
# are the twin's nominal values: replace them with the cell's calibration results.
name: lab
clock: wall
tick_hz: 20
part: ../parts/assembly_object_1.yaml
devices:
  base:
    type: mir_rest
    options:
      host: 192.168.12.20          # PLACEHOLDER: the MiR100's address
      port: 80
      user: distributor            # PLACEHOLDER: a MiR user with mission rights
      password_env: SCREWDRIVE_MIR_PASSWORD
      timeout_s: 2.0
      poll_s: 0.25
      mission_timeout_s: 300
      missions: {home: "Go home", ws1: "Go to WS1"}   # PLACEHOLDER: goal -> mission name on the robot
      dock_mission: "Dock to marker"                  # a mission with a docking action and a `marker` parameter
      dock_parameter: marker
      undock_mission: "Undock"
  arm:
    type: ur_rtde
    options:
      host: 192.168.12.10          # PLACEHOLDER: the UR5e controller (remote control mode on)
      tcp: [0, 0, 0, 0, 0, 0]      # controller TCP = flange: every pose in the tree is a flange pose
      payload_kg: 1.35             # PLACEHOLDER: screwdriver + camera + bracket
      payload_cog: [0.0, -0.01, 0.08]
      max_speed_l: 0.25
      max_speed_j: 1.05
      dashboard_recovery: true     # the tree's policy still decides when to ask for it
  screwdriver:
    type: kolver_serial
    options:
      port: /dev/serial/by-id/usb-FTDI_USB-RS232-if00-port0   # PLACEHOLDER
      baudrate: 9600
      result_timeout_s: 30
      torque_unit: Nm
      # line_format: set to the controller's actual result line (see README, "Kolver line format")
  # The I/O-wired alternative (start and OK/NOK on the UR tool I/O):
  #   screwdriver:
  #     type: kolver_io
  #     options: {arm: arm, start: "tool:0", ok: "tool:0", nok: "tool:1", program_bits: ["standard:0", "standard:1"]}
  arm_camera:
    type: pylon
    options:
      serial: "40000000"           # PLACEHOLDER: the Basler's serial number
      exposure_us: 5000
      gain_db: 0
      pixel_format: Mono8
  workstation:
    type: station_tcp
    options:
      host: 192.168.12.30          # PLACEHOLDER: the workstation's Raspberry Pi
      port: 5700
      token_env: SCREWDRIVE_STATION_TOKEN
      timeout_s: 3.0
      capture_timeout_s: 10.0
geometry:
  # UR5e base on the MiR100 top, turned so that the arm's -x (where home_q reaches) faces forward
  T_M_B: {xyz: [0.20, 0.0, 0.36], rpy_deg: [0, 0, 180]}
  start_pose: [0.0, 0.0, 0.0]
  goals:  # x, y (m), yaw (deg) in the map
    home: [0.0, 0.0, 0.0]
    ws1: [11.4, 6.0, 0.0]  # in front of workstation 1's marker
  markers:
    ws1: {dock_pose: [12.0, 6.0, 0.0], workstation: ws1}
  # UR5e "tool down" pose: flange z points at the floor, flange 0.49 m out along the arm base -x
  home_q: [0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0]
calibration:
  # Arm camera 60 mm off the flange axis, turned 90 deg so that at home its image u runs along WS x
  T_F_C: {xyz: [0.0, 0.06, 0.03], rpy_deg: [0, 0, 90]}
  # Screwdriver tip 200 mm out along the flange z, 40 mm the other side of the axis; z screws in
  T_F_TCP: {xyz: [0.0, -0.04, 0.20], rpy_deg: [0, 0, 0]}
  arm_camera:  # Basler a2A2448-23gcBAS behind a 12 mm lens: f = 12 mm / 3.45 um
    {width: 2448, height: 2048, fx: 3478.26, fy: 3478.26, cx: 1223.5, cy: 1023.5}
  # WS in the arm base after a nominal dock at `marker`: the arm camera is over the part at home_q
  T_B_WS: {xyz: [-0.432, -0.133, 0.108], rpy_deg: [0, 0, 0]}
  marker: ws1
  part_seat: {xyz: [0.0, 0.0, 0.06]}  # bottom-face centre of a seated part, in WS
  gripper: {xyz: [0.0, 0.0, 0.07]}  # top of the jaws: they hold the lowest 10 mm of the part
  camera_standoff_m: 0.25
  approach_clearance_m: 0.02
  stations:
    # c1 looks along -x at the part's +x face, so its image u runs along WS +y and the top edge
    # tilts by the ROLL; c2 looks along -y, u along WS -x, and shows the PITCH. Both sit 15 mm below
    # Assembly Object 1's top face (0.10 m in WS) so the near top edge is the silhouette.
    # Alg. 1 height: h = k1 (y_ref - y) + k2, k1 = distance to the near face / f (object 1).
    c1:
      eye: [0.50, 0.0, 0.085]
      target: [0.0, 0.0, 0.085]
      measures: roll
      intrinsics: {width: 1920, height: 1080, fx: 1360.0, fy: 1360.0, cx: 959.5, cy: 539.5}
      delta_cal_deg: 0.0
      k1: 0.3125  # 425 mm / 1360 px
      k2: 85.0
      y_ref_px: 539.5
    c2:
      eye: [0.0, 0.50, 0.085]
      target: [0.0, 0.0, 0.085]
      measures: pitch
      intrinsics: {width: 1920, height: 1080, fx: 1360.0, fy: 1360.0, cx: 959.5, cy: 539.5}
      delta_cal_deg: 0.0
      k1: 0.3309  # 450 mm / 1360 px
      k2: 85.0
      y_ref_px: 539.5

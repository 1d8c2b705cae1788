# The twin's noise budget: every random range and noise level, with where its number comes from.
# Spread entries: {dist: normal|uniform, scale: sigma or half-width, mean, source}.
# Value entries: {value, source}. Units are in the key names. Do not tune these to make results
# look good: change a number only when a better source says so, and cite it.
placement:  # the part in the pneumatic gripper relative to its nominal seat, drawn once per cycle
  roll_deg: {dist: uniform, scale: 3.0, source: "assumption: the paper randomises operator placement (Sec. 5.4) without giving a range; Sec. 7 says the pipeline copes with 'significant angular deviations'; +-3 deg keeps the M4 tilt term below the allowance"}
  pitch_deg: {dist: uniform, scale: 3.0, source: "assumption, as roll_deg"}
  yaw_deg: {dist: uniform, scale: 2.0, source: "assumption: the gripper jaws constrain yaw more than roll/pitch"}
  height_mm: {dist: uniform, scale: 2.0, source: "assumption: seating depth in the jaws; the paper estimates h with the station cameras (Sec. 4.2.1, Alg. 1)"}
  x_mm: {dist: uniform, scale: 3.0, source: "assumption: jaw travel / operator placement"}
  y_mm: {dist: uniform, scale: 3.0, source: "assumption: jaw travel / operator placement"}
docking:  # final docked platform pose minus the nominal docked pose, per docking
  x_mm: {dist: normal, scale: 5.0, source: "ASSUMPTION (facts.md: MiR100 docking accuracy to a VL marker is open; not found in the search corpus): sigma 5 mm; the paper compensates docking error with perception, Sec. 4.1"}
  y_mm: {dist: normal, scale: 5.0, source: "ASSUMPTION, as docking.x_mm"}
  yaw_deg: {dist: normal, scale: 0.5, source: "ASSUMPTION, as docking.x_mm"}
arm:
  repeatability_mm: {dist: normal, scale: 0.0083, source: "UR5e datasheet: pose repeatability +-0.03 mm (ISO 9283). ISO RP = mean(D) + 3 SD(D); for isotropic 3D Gaussian noise RP = 3.62 sigma, so sigma per axis = 0.03 / 3.62"}
  repeatability_deg: {dist: normal, scale: 0.002, source: "assumption: orientation repeatability, not on the UR5e datasheet; 0.03 mm over a ~0.85 m reach is ~0.002 deg"}
  max_tcp_speed_m_s: {value: 1.0, source: "UR5e datasheet: typical TCP speed 1 m/s"}
  max_joint_speed_rad_s: {value: 3.14, source: "UR5e datasheet: joint speed +-180 deg/s"}
calibration:  # true extrinsics minus the nominal (calibrated) ones in the cell file, drawn per cycle
  arm_camera_translation_mm: {dist: normal, scale: 0.1, source: "assumption: residual of the LM camera/TCP calibration (paper Sec. 4.3.2, eqs. 11-12); the paper's end-to-end accuracy 0.21-0.50 mm (Table 3) bounds the sum of all error sources"}
  arm_camera_rotation_deg: {dist: normal, scale: 0.05, source: "assumption, as arm_camera_translation_mm"}
  tcp_translation_mm: {dist: normal, scale: 0.1, source: "assumption, as arm_camera_translation_mm (touch-based TCP points, Sec. 4.3.2)"}
  tcp_rotation_deg: {dist: normal, scale: 0.05, source: "assumption, as arm_camera_translation_mm"}
  station_camera_translation_mm: {dist: normal, scale: 1.0, source: "assumption: residual of the height calibration k1, k2, y_ref (Alg. 1, line 25)"}
  station_camera_rotation_deg: {dist: normal, scale: 0.05, source: "paper Sec. 4.3.1: the angular offset delta_j (eq. 10) is measured with a 0.1 deg inclinometer; half its resolution as the residual"}
arm_camera:
  width: {value: 2448, source: "Basler ace 2 a2A2448-23gcBAS: 2448 x 2048 px (Sony IMX264)"}
  height: {value: 2048, source: "Basler ace 2 a2A2448-23gcBAS"}
  pixel_um: {value: 3.45, source: "Basler ace 2 a2A2448-23gcBAS: 3.45 um x 3.45 um pixels"}
  focal_mm: {value: 12.0, source: "assumption: lens not named in the paper; 12 mm gives a ~176 x 147 mm field at 250 mm, enough for Assembly Object 1's hole pattern"}
  read_noise_e: {value: 2.4, source: "assumption: IMX264-class temporal dark noise (EMVA 1288 reports ~2-3 e-); check Basler's EMVA sheet"}
  full_well_e: {value: 10500.0, source: "assumption: IMX264-class saturation capacity ~10.5 ke-; 8-bit output -> 41 e-/DN"}
  blur_sigma_px: {value: 0.8, source: "assumption: lens MTF + focus at f/8; the station view uses 1.0"}
  vignetting: {value: 0.25, source: "assumption: ring light (Wenglor LRLW100) fall-off x lens vignetting at the corner"}
  frame_time_s: {value: 0.06, source: "Basler a2A2448-23: 23 fps (43 ms) + GigE transfer"}
station_camera:
  width: {value: 1920, source: "Logitech C922 Pro: 1080p at 30 fps"}
  height: {value: 1080, source: "Logitech C922 Pro"}
  focal_px: {value: 1360.0, source: "Logitech C922 Pro: 78 deg diagonal field of view -> f = 1101 px / tan(39 deg)"}
  noise_sigma_dn: {value: 2.5, source: "assumption: consumer webcam sensor at indoor LED-panel light"}
  blur_sigma_px: {value: 1.0, source: "assumption: fixed-focus-class webcam optics at 0.5 m"}
  vignetting: {value: 0.3, source: "assumption"}
  light_gradient: {value: 0.35, source: "assumption: LED panels beside the cameras (paper Sec. 3) light the scene unevenly"}
  jpeg_quality: {value: 90, source: "assumption: the C922 streams 1080p as MJPEG over USB; quality ~90"}
  frame_time_s: {value: 0.1, source: "C922: 30 fps plus USB/MJPEG decode on the Raspberry Pi 5"}
base:
  nav_speed_m_s: {value: 1.0, source: "MiR100 datasheet: max speed 1.5 m/s forward; 1.0 m/s as the planner's average with turns (assumption)"}
  nav_overhead_s: {value: 6.0, source: "assumption: mission queueing, path planning, final alignment"}
  docking_s: {dist: uniform, scale: 3.0, mean: 15.0, source: "assumption: marker search + docking manoeuvre, 12-18 s"}
  undock_s: {value: 5.0, source: "assumption"}
screwdriver:
  tighten_time_s: {dist: uniform, scale: 0.3, mean: 1.5, source: "assumption: tightening ~1-2 s"}
  target_torque_nm: {value: 2.2, source: "assumption: M4 8.8 into an aluminium thread; within the Kolver PLUTO range (unverified)"}
  final_angle_deg: {dist: normal, scale: 40.0, mean: 1800.0, source: "assumption: ~5 turns of a 0.7 mm-pitch M4 over a 3.5 mm engagement"}
  torque_noise_nm: {value: 0.03, source: "assumption: transducer noise"}
  engagement_mm: {value: 2.0, source: "assumption: the tilt term is angle x 2 mm, the depth at which the screw's first full thread must sit in the bore"}
  contact_window_mm: {value: 1.0, source: "assumption: spring-loaded bit compliance; the tip must be within +-1 mm of the surface along the hole axis"}
  program_select_s: {value: 0.2, source: "assumption: RS232 round trip"}
workstation:
  lights_s: {value: 0.3, source: "assumption: Bluetooth LED panel switching (paper Sec. 3)"}

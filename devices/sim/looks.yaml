# The twin's looks: how the scene appears to the cameras (screwdrive.devices.sim.looks).
# Every value is {value, source}; a look with `base:` takes its base's values and overrides some.
# `paper` is the default: the cell as the paper's figures and text show it. The paper's figures
# are photographs the text only describes (Fig. 1: the cell; Fig. 3: a station image; Fig. 6:
# the objects; Fig. 7: segmentation examples), so most grey levels are assumptions; what the text
# does say (metallic parts, dedicated ring and panel lights, variable backgrounds) is cited.
# Do not tune a value to make a result look good: change it when a better source says so.
looks:
  paper:
    description: "the paper's cell: bright metal part in aluminium jaws, cluttered lab behind, ring light and LED panels on"
    part_bgr: {value: [178, 174, 170], source: "paper Sec. 1 and 6 (metallic parts, reflective metallic surfaces) and Fig. 6 (Assembly Object 1 photographed as bare metal); grey level: assumption, bead-blasted aluminium at ~70% of white under the panels"}
    part_texture_dn: {value: 6, source: "assumption: blasted-surface sheen, +-6 DN"}
    jaw_bgr: {value: [150, 150, 152], source: "assumption: Fig. 1 shows a pneumatic gripper holding the object but the text gives no finish; bare aluminium jaws (the usual jaw blank material), a little darker than the part's blasted face since machined faces reflect the panels' light away from the lens"}
    jaw_texture_dn: {value: 4, source: "assumption"}
    background: {value: cluttered, source: "paper Sec. 6 on Fig. 7: masks are imprecise 'in regions with low contrast or variable background': a lab, not a backdrop"}
    background_dn: {value: 90, source: "assumption: a muted lab wall, the mean of the old twin's 70-110 range"}
    lighting: {value: dedicated, source: "paper Sec. 3 and Fig. 1: LED panel lights mounted near the station cameras; Wenglor LRLW100 ring light around the arm camera's lens"}
    room_light_level: {value: 0.45, source: "assumption: ceiling light only, relative to the LED panels at the part"}
    exposure: {value: 1.0, source: "assumption: exposure set for the lit part (the reference)"}
    white_balance_bgr: {value: [1.0, 1.0, 1.0], source: "assumption: white balance set under the LED panels (the reference)"}
    arm_metal_dn: {value: 200, source: "assumption: flat machined aluminium, specular towards the coaxial ring light (LRLW100, paper Sec. 3)"}
    arm_chamfer_dn: {value: 95, source: "assumption: a 45-degree chamfer reflects the ring light away from the lens"}
    arm_bore_dn: {value: 22, source: "assumption: the bore is a dark well"}
    arm_background_dn: {value: 45, source: "assumption: jaws and table outside the ring light's cone"}
    arm_recess_wall_dn: {value: 70, source: "assumption"}
    arm_recess_floor_dn: {value: 178, source: "assumption: ~(Z / (Z + 15 mm))^2 of the top face's level: farther from the ring light"}
    arm_screw_head_dn: {value: 215, source: "assumption: ISO 7380 button head, polished"}
    arm_screw_socket_dn: {value: 30, source: "assumption"}
    arm_texture_dn: {value: 6, source: "assumption: milling / anodising variation, +-6 DN"}
    station_dist: {value: null, source: "the cell's calibrated distortion (intrinsics dist)"}
    arm_dist: {value: null, source: "the cell's calibrated distortion (intrinsics dist)"}
  dark_anodised:
    base: paper
    description: "a black-anodised part: low contrast against the jaws and the bores"
    part_bgr: {value: [52, 50, 50], source: "assumption: black anodised aluminium reflects ~5-20% (reads ~50 DN under the panels)"}
    part_texture_dn: {value: 3, source: "assumption"}
    arm_metal_dn: {value: 72, source: "assumption: black anodise under the coaxial ring light, still somewhat specular"}
    arm_chamfer_dn: {value: 45, source: "assumption: chamfer anodised with the face (machined before anodising)"}
    arm_bore_dn: {value: 16, source: "assumption"}
    arm_recess_floor_dn: {value: 64, source: "assumption: as paper's recess floor, scaled with the face"}
    arm_texture_dn: {value: 3, source: "assumption"}
  black_jaws:
    base: paper
    description: "near-black jaws (the old twin's look; no source for the paper's cell)"
    jaw_bgr: {value: [40, 40, 42], source: "assumption: black-anodised or blackened steel jaws; the twin's earlier default, which had no source"}
    jaw_texture_dn: {value: 2, source: "assumption"}
  plain_background:
    base: paper
    description: "a plain backdrop behind the part"
    background: {value: plain, source: "assumption: a uniform grey board behind the gripper"}
  room_light:
    base: paper
    description: "the dedicated lights off: ceiling light only"
    lighting: {value: room, source: "assumption: ring light and LED panels off; light from above"}
    arm_metal_dn: {value: 120, source: "assumption: without the coaxial ring light the flat face is lit diffusely"}
    arm_chamfer_dn: {value: 105, source: "assumption: under diffuse light the chamfer is nearly as bright as the face"}
    arm_bore_dn: {value: 28, source: "assumption"}
    arm_recess_floor_dn: {value: 90, source: "assumption: the recess walls shade the floor from room light"}
  overexposed:
    base: paper
    description: "exposure 1.5x: the bright metal clips"
    exposure: {value: 1.5, source: "assumption: half a stop of auto-exposure overshoot"}
  underexposed:
    base: paper
    description: "exposure 0.55x: a dim, noisier image"
    exposure: {value: 0.55, source: "assumption: about one stop under"}
  warm_white_balance:
    base: paper
    description: "white balance off towards warm (tungsten-like)"
    white_balance_bgr: {value: [0.80, 1.0, 1.22], source: "assumption: a warm cast, blue gain 0.8 and red gain 1.22"}
  lens_distortion:
    base: paper
    description: "lenses with distortion the cell may not have calibrated (C922 and 12 mm C-mount)"
    station_dist: {value: [0.08, -0.20, 0.0, 0.0, 0.10], source: "assumption: the order of published OpenCV calibrations of 1080p Logitech webcams at fx ~1390 px (not a C922 datasheet value: Logitech publishes none)"}
    arm_dist: {value: [-0.024, 0.0, 0.0, 0.0, 0.0], source: "assumption: -0.5% at the corner of a 2/3-inch sensor, the order 12 mm C-mount machine-vision lens datasheets quote (the paper does not name the lens)"}
  # Two looks added after the model was trained and the gates were tuned, and never used for either:
  # a colour the twin had not drawn and a backdrop brighter than the part.
  blue_anodised:
    base: paper
    description: "a blue-anodised part: colour contrast against the wall, little grey contrast"
    part_bgr: {value: [150, 92, 46], source: "assumption: blue anodise (type II, dyed) under white LED panels; its grey level (~84 DN) is close to the wall's"}
    part_texture_dn: {value: 4, source: "assumption"}
    arm_metal_dn: {value: 112, source: "assumption: a dyed anodise absorbs much of the ring light's white; the mono arm camera sees a mid grey"}
    arm_chamfer_dn: {value: 62, source: "assumption: chamfer anodised with the face"}
    arm_bore_dn: {value: 18, source: "assumption"}
    arm_recess_floor_dn: {value: 99, source: "assumption: as paper's recess floor, scaled with the face"}
    arm_texture_dn: {value: 4, source: "assumption"}
  bright_backdrop:
    base: paper
    description: "a white-painted board behind the gripper: the wall is brighter than the part"
    background: {value: plain, source: "assumption: a uniform board, as plain_background"}
    background_dn: {value: 200, source: "assumption: white paint under the LED panels reads brighter than the bead-blasted part (178)"}

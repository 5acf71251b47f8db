table: truth
description: >
  Ground truth of one simulated session (stage sample, data/raw/sample/truth/<session>.parquet),
  never read by a feature stage. One row per generated sample of each stream, told apart by
  `stream`: "face" (one per camera-a frame), "hand" (one per camera-b frame), "joints" (one per
  JointState), "glove" (one per glove frame), "trial" (one per trial). Columns a stream does not
  have are null. time_ns is the message's header stamp (face, hand, joints) or its log time
  (glove, and trial = the log time of the "start" event). Positions are metres; base_link is the
  UR5 base frame; camera_b is camera_b_optical (x right, y down, z forward). Head angles follow
  stages/core/geometry.py (R = Rz(roll) Ry(yaw) Rx(pitch) in camera_a_optical, relative to the
  frontal pose, NOT to the participant's neutral pose). Dropped frames and glove gaps keep their
  rows (dropped = true), so each accuracy check picks the frames it wants (e.g. marker_visible).
columns:
  - {name: session, dtype: String, unit: "", description: "session name, e.g. p01-reach"}
  - {name: stream, dtype: String, unit: "", description: "face, hand, joints, glove or trial"}
  - {name: time_ns, dtype: Int64, unit: ns, description: "header stamp (face, hand, joints) or log time (glove, trial start), ns since the Unix epoch"}
  - {name: trial, dtype: Int64, unit: "", description: "trial number (trial rows; other rows: the trial whose start..end contains time_ns)", nullable: true}
  - {name: head_roll_deg, dtype: Float64, unit: deg, description: "face: head roll in camera_a_optical", nullable: true}
  - {name: head_pitch_deg, dtype: Float64, unit: deg, description: "face: head pitch in camera_a_optical (positive: face turned down)", nullable: true}
  - {name: head_yaw_deg, dtype: Float64, unit: deg, description: "face: head yaw in camera_a_optical (positive: toward the image's left)", nullable: true}
  - {name: face_in_view, dtype: Boolean, unit: "", description: "face: at least 98% of the 468 mesh vertices project inside the image", nullable: true}
  - {name: face_x_m, dtype: Float64, unit: m, description: "face: canonical face origin in camera_a_optical, x", nullable: true}
  - {name: face_y_m, dtype: Float64, unit: m, description: "face: canonical face origin in camera_a_optical, y", nullable: true}
  - {name: face_z_m, dtype: Float64, unit: m, description: "face: canonical face origin in camera_a_optical, z (distance along the axis)", nullable: true}
  - {name: marker_x_m, dtype: Float64, unit: m, description: "hand: marker centre in base_link, x", nullable: true}
  - {name: marker_y_m, dtype: Float64, unit: m, description: "hand: marker centre in base_link, y", nullable: true}
  - {name: marker_z_m, dtype: Float64, unit: m, description: "hand: marker centre in base_link, z", nullable: true}
  - {name: marker_cam_x_m, dtype: Float64, unit: m, description: "hand: marker centre in camera_b_optical, x", nullable: true}
  - {name: marker_cam_y_m, dtype: Float64, unit: m, description: "hand: marker centre in camera_b_optical, y", nullable: true}
  - {name: marker_cam_z_m, dtype: Float64, unit: m, description: "hand: marker centre in camera_b_optical, z", nullable: true}
  - {name: marker_u_px, dtype: Float64, unit: px, description: "hand: marker centre in the image, column", nullable: true}
  - {name: marker_v_px, dtype: Float64, unit: px, description: "hand: marker centre in the image, row", nullable: true}
  - {name: marker_in_view, dtype: Boolean, unit: "", description: "hand: all four marker corners inside the image and the printed face toward the camera", nullable: true}
  - {name: view_angle_deg, dtype: Float64, unit: deg, description: "hand: angle between the marker normal and the line to the camera", nullable: true}
  - {name: blur_px, dtype: Float64, unit: px, description: "face, hand: length of the motion-blur streak (image motion of the nose tip / marker centre during the exposure)", nullable: true}
  - {name: dropped, dtype: Boolean, unit: "", description: "face, hand, joints, glove: the message was never written (a dropped camera frame, a glove gap; lab preset)", nullable: true}
  - {name: stamp_error_ns, dtype: Int64, unit: ns, description: "face, hand: header stamp minus the true exposure time (stamp jitter; 0 in the clean preset)", nullable: true}
  - {name: light_gain, dtype: Float64, unit: "", description: "face, hand: illumination gain of the frame, drift, steps and mains flicker over the exposure (1 = as rendered)", nullable: true}
  - {name: marker_occluded, dtype: Float64, unit: "", description: "hand: share of the marker's black square hidden by an occluder (0..1)", nullable: true}
  - {name: marker_visible, dtype: Boolean, unit: "", description: "hand: in view, written, not occluded at all, view_angle_deg <= sample.lab.marker_max_view_deg", nullable: true}
  - {name: face_visible, dtype: Boolean, unit: "", description: "face: in view, written, |head_yaw_deg| <= sample.lab.face_max_yaw_deg", nullable: true}
  - {name: tool0_x_m, dtype: Float64, unit: m, description: "joints: tool0 in base_link, x (forward kinematics of the true joints)", nullable: true}
  - {name: tool0_y_m, dtype: Float64, unit: m, description: "joints: tool0 in base_link, y", nullable: true}
  - {name: tool0_z_m, dtype: Float64, unit: m, description: "joints: tool0 in base_link, z", nullable: true}
  - {name: shadow_deg, dtype: "List[Float64]", unit: deg, description: "glove: the 24 Shadow joint angles in SHADOW_JOINTS order (report Table 2)", nullable: true}
  - {name: trial_end_ns, dtype: Int64, unit: ns, description: "trial: log time of the end event", nullable: true}
  - {name: head_onset_ns, dtype: Int64, unit: ns, description: "trial (reach): the head starts turning", nullable: true}
  - {name: reach_onset_ns, dtype: Int64, unit: ns, description: "trial (reach): the hand starts moving", nullable: true}
  - {name: reach_end_ns, dtype: Int64, unit: ns, description: "trial (reach): the hand stops (after any correction)", nullable: true}
  - {name: label_x_m, dtype: Float64, unit: m, description: "trial (reach): tool0 at reach end in base_link, x (the label)", nullable: true}
  - {name: label_y_m, dtype: Float64, unit: m, description: "trial (reach): tool0 at reach end, y", nullable: true}
  - {name: label_z_m, dtype: Float64, unit: m, description: "trial (reach): tool0 at reach end, z", nullable: true}
  - {name: end_x_m, dtype: Float64, unit: m, description: "trial (reach): where the marker stops in base_link, x", nullable: true}
  - {name: end_y_m, dtype: Float64, unit: m, description: "trial (reach): where the marker stops, y", nullable: true}
  - {name: end_z_m, dtype: Float64, unit: m, description: "trial (reach): where the marker stops, z", nullable: true}
  - {name: robot_moved, dtype: Boolean, unit: "", description: "trial (reach): the robot moved during the reach", nullable: true}
  - {name: corrective, dtype: Boolean, unit: "", description: "trial (reach): the reach has a corrective sub-movement", nullable: true}
  - {name: gaze_yaw_deg, dtype: Float64, unit: deg, description: "trial (reach): gaze shift to the label, about base_link +z from facing -x", nullable: true}
  - {name: gaze_pitch_deg, dtype: Float64, unit: deg, description: "trial (reach): gaze elevation to the label (positive up)", nullable: true}
  - {name: head_turn_yaw_deg, dtype: Float64, unit: deg, description: "trial (reach): planned head yaw turn = k max(0, |gaze yaw| - d) with the gaze's sign", nullable: true}
  - {name: head_turn_pitch_deg, dtype: Float64, unit: deg, description: "trial (reach): planned head pitch turn, same law", nullable: true}
  - {name: head_gain, dtype: Float64, unit: "", description: "trial: the participant's k", nullable: true}
  - {name: head_deadzone_deg, dtype: Float64, unit: deg, description: "trial: the participant's d", nullable: true}
  - {name: pose, dtype: Int64, unit: "", description: "trial (poses): report pose 1..5", nullable: true}
  - {name: repetition, dtype: Int64, unit: "", description: "trial (poses): repetition 1..5", nullable: true}

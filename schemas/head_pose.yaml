table: head_pose
description: >
  Head pose per camera-a frame (stage head_pose), one row per decodable frame, sorted by time
  (a repeated stamp keeps its first frame; metrics count the rest as duplicate_stamp);
  frames without a face are rows with face_found = false and null angles. Convention
  (stages/core/geometry.py): R = Rz(roll) Ry(yaw) Rx(pitch) in the camera optical frame (x right,
  y down, z forward), relative to the frontal pose in which the face looks straight into the
  camera. Signs, as the camera sees the person: pitch > 0 turns the face down (chin toward the
  chest), yaw > 0 turns the face toward the image's left (the person's own right), roll > 0
  tilts the head clockwise in the image. *_raw are these angles as measured (zero = facing the
  camera squarely). roll/pitch/yaw are the turn away from the participant's neutral pose:
  angles of R @ R_neutral^T, R_neutral from the median raw angles of the calibration window
  (head_pose.neutral: the frames before the first /trial start, or the first
  head_pose.neutral_window_s seconds); a participant whose neutral pose looks straight at the
  camera reads zero in both. The metrics JSON gives the neutral angles used.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "frame time (header stamp or log time, per roles.time_source)"}
  - {name: face_found, dtype: Boolean, unit: "", description: "landmarks found and the pose solved"}
  - {name: roll_raw, dtype: Float64, unit: deg, description: "roll about the optical axis, before the neutral offset", nullable: true}
  - {name: pitch_raw, dtype: Float64, unit: deg, description: "pitch about camera x, before the neutral offset", nullable: true}
  - {name: yaw_raw, dtype: Float64, unit: deg, description: "yaw about camera y, before the neutral offset", nullable: true}
  - {name: reproj_err_px, dtype: Float64, unit: px, description: "mean distance between the 468 landmarks and the fitted canonical mesh", nullable: true}
  - {name: face_score, dtype: Float64, unit: "", description: "FaceMesh face-presence probability (0..1); 0 when nothing was detected"}
  - {name: redetected, dtype: Boolean, unit: "", description: "the face detector ran on this frame (tracking was lost or a chunk began)"}
  - {name: head_x_m, dtype: Float64, unit: m, description: "canonical face origin in the camera optical frame, x", nullable: true}
  - {name: head_y_m, dtype: Float64, unit: m, description: "canonical face origin in the camera optical frame, y", nullable: true}
  - {name: head_z_m, dtype: Float64, unit: m, description: "canonical face origin in the camera optical frame, z (distance)", nullable: true}
  - {name: roll, dtype: Float64, unit: deg, description: "roll relative to the neutral pose", nullable: true}
  - {name: pitch, dtype: Float64, unit: deg, description: "pitch relative to the neutral pose", nullable: true}
  - {name: yaw, dtype: Float64, unit: deg, description: "yaw relative to the neutral pose", nullable: true}
  - {name: jump, dtype: Boolean, unit: "", description: "temporal-consistency flag: some angle differs from the median of the neighbouring found frames by more than head_pose.jump_deg"}

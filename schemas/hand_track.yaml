table: hand_track
description: >
  Glove marker track per camera-b frame (stage hand_track), one row per decodable frame (a repeated
  stamp keeps its first frame), sorted by
  time; frames without the marker are rows with detected = false. Marker: cv2.aruco
  (hand_track.dictionary, id hand_track.marker_id, side hand_track.marker_size_m) with sub-pixel
  corners, pose by cv2.solvePnP SOLVEPNP_IPPE_SQUARE; x, y, z is the marker centre in the UR5
  base_link frame through /tf_static (base_link -> camera_b_optical). With hand_track.board (a
  grid or ChArUco board instead of one marker) x, y, z and cam_* are the board's centre, or the
  point hand_track.board.point_m in the board frame (origin at the top-left outer corner, x right,
  y down, z into the board), from cv2.solvePnP SOLVEPNP_IPPE + LM over every marker corner and
  ChArUco saddle seen; marker_id is then the lowest board id seen and reproj_err_px the RMS over
  those points. A detection that would
  need a speed above hand_track.max_speed_m_s from the last accepted point is rejected: rejected
  = true and x, y, z null (cam_* keep the measurement).
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "frame time (header stamp or log time, per roles.time_source)"}
  - {name: detected, dtype: Boolean, unit: "", description: "the marker with the configured id was found and its pose solved"}
  - {name: marker_id, dtype: Int64, unit: "", description: "id of the marker found", nullable: true}
  - {name: cam_x, dtype: Float64, unit: m, description: "marker centre in the camera optical frame, x (right)", nullable: true}
  - {name: cam_y, dtype: Float64, unit: m, description: "marker centre in the camera optical frame, y (down)", nullable: true}
  - {name: cam_z, dtype: Float64, unit: m, description: "marker centre in the camera optical frame, z (forward)", nullable: true}
  - {name: reproj_err_px, dtype: Float64, unit: px, description: "RMS reprojection error of the 4 corners", nullable: true}
  - {name: x, dtype: Float64, unit: m, description: "marker centre in base_link, x (null when not detected or rejected)", nullable: true}
  - {name: y, dtype: Float64, unit: m, description: "marker centre in base_link, y", nullable: true}
  - {name: z, dtype: Float64, unit: m, description: "marker centre in base_link, z", nullable: true}
  - {name: rejected, dtype: Boolean, unit: "", description: "detection rejected by the speed-limit outlier filter"}

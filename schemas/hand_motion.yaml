table: hand_motion
description: >
  Hand-motion dataset (stage motion_dataset), one row per 10 fps time step of one pose repetition:
  the glove table's rows inside the /trial window that carries the pose and repetition ids,
  numbered by step from 0. A repetition spanning a glove gap is kept, its pieces told apart by segment.
  Joints in the report's Table 2 order (stages.kinematics.rokoko.SHADOW_JOINTS),
  NORMALIZED as data/datasets/hand_motion.norm.json says: degrees = value * std[joint] + mean[joint]
  (divide360: mean 0, std 360; zscore: statistics of the training split of motion_dataset.zscore_fold).
  Keys: "{session}/{pose}/{repetition}".
columns:
  - {name: session, dtype: String, unit: "", description: "session (recording) name"}
  - {name: participant, dtype: String, unit: "", description: "participant id (session name before the separator, or motion_dataset.participants)"}
  - {name: pose, dtype: Int64, unit: "", description: "pose id 1..5 (from the /trial start event)"}
  - {name: repetition, dtype: Int64, unit: "", description: "repetition 1..5 (from the /trial start event)"}
  - {name: step, dtype: Int64, unit: "", description: "time step within the repetition, from 0 (10 fps)"}
  - {name: segment, dtype: Int64, unit: "", description: "piece of the repetition, from 0, one more after each glove gap longer than glove.max_gap_s (no forecast window crosses a change)"}
  - {name: time_ns, dtype: Int64, unit: ns, description: "grid time of the glove sample"}
  - {name: FF1, dtype: Float64, unit: "1", description: "Shadow joint FF1, normalized (see hand_motion.norm.json)"}
  - {name: MF1, dtype: Float64, unit: "1", description: "Shadow joint MF1, normalized (see hand_motion.norm.json)"}
  - {name: RF1, dtype: Float64, unit: "1", description: "Shadow joint RF1, normalized (see hand_motion.norm.json)"}
  - {name: LF1, dtype: Float64, unit: "1", description: "Shadow joint LF1, normalized (see hand_motion.norm.json)"}
  - {name: FF2, dtype: Float64, unit: "1", description: "Shadow joint FF2, normalized (see hand_motion.norm.json)"}
  - {name: MF2, dtype: Float64, unit: "1", description: "Shadow joint MF2, normalized (see hand_motion.norm.json)"}
  - {name: RF2, dtype: Float64, unit: "1", description: "Shadow joint RF2, normalized (see hand_motion.norm.json)"}
  - {name: LF2, dtype: Float64, unit: "1", description: "Shadow joint LF2, normalized (see hand_motion.norm.json)"}
  - {name: FF3, dtype: Float64, unit: "1", description: "Shadow joint FF3, normalized (see hand_motion.norm.json)"}
  - {name: MF3, dtype: Float64, unit: "1", description: "Shadow joint MF3, normalized (see hand_motion.norm.json)"}
  - {name: RF3, dtype: Float64, unit: "1", description: "Shadow joint RF3, normalized (see hand_motion.norm.json)"}
  - {name: LF3, dtype: Float64, unit: "1", description: "Shadow joint LF3, normalized (see hand_motion.norm.json)"}
  - {name: FF4, dtype: Float64, unit: "1", description: "Shadow joint FF4, normalized (see hand_motion.norm.json)"}
  - {name: MF4, dtype: Float64, unit: "1", description: "Shadow joint MF4, normalized (see hand_motion.norm.json)"}
  - {name: RF4, dtype: Float64, unit: "1", description: "Shadow joint RF4, normalized (see hand_motion.norm.json)"}
  - {name: LF4, dtype: Float64, unit: "1", description: "Shadow joint LF4, normalized (see hand_motion.norm.json)"}
  - {name: LF5, dtype: Float64, unit: "1", description: "Shadow joint LF5, normalized (see hand_motion.norm.json)"}
  - {name: TH1, dtype: Float64, unit: "1", description: "Shadow joint TH1, normalized (see hand_motion.norm.json)"}
  - {name: TH2, dtype: Float64, unit: "1", description: "Shadow joint TH2, normalized (see hand_motion.norm.json)"}
  - {name: TH3, dtype: Float64, unit: "1", description: "Shadow joint TH3, normalized (see hand_motion.norm.json)"}
  - {name: TH4, dtype: Float64, unit: "1", description: "Shadow joint TH4, normalized (see hand_motion.norm.json)"}
  - {name: TH5, dtype: Float64, unit: "1", description: "Shadow joint TH5, normalized (see hand_motion.norm.json)"}
  - {name: WR1, dtype: Float64, unit: "1", description: "Shadow joint WR1, normalized (see hand_motion.norm.json)"}
  - {name: WR2, dtype: Float64, unit: "1", description: "Shadow joint WR2, normalized (see hand_motion.norm.json)"}

table: trials
description: Trial events of one recording (ingest), from the trials role; std_msgs/String JSON {"trial", "event", optional "pose", "repetition"}.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "log time of the event"}
  - {name: trial, dtype: Int64, unit: "", description: "trial number"}
  - {name: event, dtype: String, unit: "", description: "start or end"}
  - {name: pose, dtype: Int64, unit: "", description: "glove pose 1..5 (pose sessions only)", nullable: true}
  - {name: repetition, dtype: Int64, unit: "", description: "repetition 1..5 (pose sessions only)", nullable: true}

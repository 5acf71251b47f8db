table: joints
description: Robot joint states of one recording (ingest), sorted by time, duplicates removed.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "time of the state (header stamp or log time, per roles.time_source)"}
  - {name: log_time_ns, dtype: Int64, unit: ns, description: "time the message was logged"}
  - {name: name, dtype: "List[String]", unit: "", description: "joint names in message order"}
  - {name: position, dtype: "List[Float64]", unit: rad, description: "joint positions, same order as name"}
  - {name: velocity, dtype: "List[Float64]", unit: rad/s, description: "joint velocities (may be empty)"}

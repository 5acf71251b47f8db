table: tf_static
description: Static transforms of one recording (ingest); child frame pose in parent frame.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "transform stamp"}
  - {name: parent, dtype: String, unit: "", description: "parent frame (e.g. base_link)"}
  - {name: child, dtype: String, unit: "", description: "child frame (e.g. camera_a_optical)"}
  - {name: tx, dtype: Float64, unit: m, description: "translation x"}
  - {name: ty, dtype: Float64, unit: m, description: "translation y"}
  - {name: tz, dtype: Float64, unit: m, description: "translation z"}
  - {name: qx, dtype: Float64, unit: "", description: "rotation quaternion x"}
  - {name: qy, dtype: Float64, unit: "", description: "rotation quaternion y"}
  - {name: qz, dtype: Float64, unit: "", description: "rotation quaternion z"}
  - {name: qw, dtype: Float64, unit: "", description: "rotation quaternion w"}

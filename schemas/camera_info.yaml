table: camera_info
description: CameraInfo messages of one camera (ingest); intrinsics in pixels.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "message time"}
  - {name: frame_id, dtype: String, unit: "", description: "optical frame name"}
  - {name: width, dtype: Int64, unit: px, description: "image width"}
  - {name: height, dtype: Int64, unit: px, description: "image height"}
  - {name: distortion_model, dtype: String, unit: "", description: "plumb_bob, ..."}
  - {name: d, dtype: "List[Float64]", unit: "", description: "distortion coefficients"}
  - {name: k, dtype: "List[Float64]", unit: px, description: "3x3 camera matrix, row-major"}
  - {name: p, dtype: "List[Float64]", unit: px, description: "3x4 projection matrix, row-major"}

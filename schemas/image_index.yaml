table: image_index
description: One row per camera frame of one recording (ingest); the pixels stay in the recording.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "frame time (header stamp or log time)"}
  - {name: log_time_ns, dtype: Int64, unit: ns, description: "time the message was logged"}
  - {name: frame_id, dtype: String, unit: "", description: "header frame_id"}
  - {name: format, dtype: String, unit: "", description: "CompressedImage format, or the Image encoding"}
  - {name: width, dtype: Int64, unit: px, description: "width (raw Image only; 0 for compressed)"}
  - {name: height, dtype: Int64, unit: px, description: "height (raw Image only; 0 for compressed)"}
  - {name: nbytes, dtype: Int64, unit: bytes, description: "size of the image data"}

table: glove_frames
description: One row per glove message of one recording (ingest); the JSON stays in the recording (the glove stage parses it), so ingest's memory does not grow with the recording.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "log time of the frame"}
  - {name: nbytes, dtype: Int64, unit: bytes, description: "size of the frame's JSON text"}

table: glove_frames
description: Raw Rokoko Studio JSON frames of one recording (ingest), one row per message; parsed by the glove stage.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "log time of the frame"}
  - {name: json, dtype: String, unit: "", description: "the frame's JSON text as received"}

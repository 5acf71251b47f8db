table: glove
description: >
  Shadow Hand joint angles from the Rokoko glove (stage glove) at the output rate (10 fps), on an
  integer-ns grid (multiples of the output period), sorted by time. Frames are parsed and mapped
  to the 24 joints of the report's Table 2 (stages/kinematics/rokoko.py: angles relative to the
  T-pose, axis convention in its docstring), unwrapped over time, resampled to the input rate,
  low-pass filtered (zero-phase FIR) and decimated. Gaps longer than glove.max_gap_s split the
  series into segments, each resampled on its own; no row is interpolated across a gap.
  <J>_deg are degrees (unwrapped, so they may leave (-180, 180]); <J> are <J>_deg / glove.scale_deg
  (360: the report's normalization). Z-scoring needs training-split statistics and is done later
  by motion_dataset on the _deg columns (params motion_dataset.normalization).
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "grid time (a multiple of the output period)"}
  - {name: segment, dtype: Int32, unit: "", description: "contiguous stretch without gaps, numbered from 0 in time order"}
  - {name: FF1_deg, dtype: Float64, unit: deg, description: "Shadow joint FF1, degrees"}
  - {name: MF1_deg, dtype: Float64, unit: deg, description: "Shadow joint MF1, degrees"}
  - {name: RF1_deg, dtype: Float64, unit: deg, description: "Shadow joint RF1, degrees"}
  - {name: LF1_deg, dtype: Float64, unit: deg, description: "Shadow joint LF1, degrees"}
  - {name: FF2_deg, dtype: Float64, unit: deg, description: "Shadow joint FF2, degrees"}
  - {name: MF2_deg, dtype: Float64, unit: deg, description: "Shadow joint MF2, degrees"}
  - {name: RF2_deg, dtype: Float64, unit: deg, description: "Shadow joint RF2, degrees"}
  - {name: LF2_deg, dtype: Float64, unit: deg, description: "Shadow joint LF2, degrees"}
  - {name: FF3_deg, dtype: Float64, unit: deg, description: "Shadow joint FF3, degrees"}
  - {name: MF3_deg, dtype: Float64, unit: deg, description: "Shadow joint MF3, degrees"}
  - {name: RF3_deg, dtype: Float64, unit: deg, description: "Shadow joint RF3, degrees"}
  - {name: LF3_deg, dtype: Float64, unit: deg, description: "Shadow joint LF3, degrees"}
  - {name: FF4_deg, dtype: Float64, unit: deg, description: "Shadow joint FF4, degrees"}
  - {name: MF4_deg, dtype: Float64, unit: deg, description: "Shadow joint MF4, degrees"}
  - {name: RF4_deg, dtype: Float64, unit: deg, description: "Shadow joint RF4, degrees"}
  - {name: LF4_deg, dtype: Float64, unit: deg, description: "Shadow joint LF4, degrees"}
  - {name: LF5_deg, dtype: Float64, unit: deg, description: "Shadow joint LF5, degrees"}
  - {name: TH1_deg, dtype: Float64, unit: deg, description: "Shadow joint TH1, degrees"}
  - {name: TH2_deg, dtype: Float64, unit: deg, description: "Shadow joint TH2, degrees"}
  - {name: TH3_deg, dtype: Float64, unit: deg, description: "Shadow joint TH3, degrees"}
  - {name: TH4_deg, dtype: Float64, unit: deg, description: "Shadow joint TH4, degrees"}
  - {name: TH5_deg, dtype: Float64, unit: deg, description: "Shadow joint TH5, degrees"}
  - {name: WR1_deg, dtype: Float64, unit: deg, description: "Shadow joint WR1, degrees"}
  - {name: WR2_deg, dtype: Float64, unit: deg, description: "Shadow joint WR2, degrees"}
  - {name: FF1, dtype: Float64, unit: "1", description: "FF1_deg / scale_deg (normalized)"}
  - {name: MF1, dtype: Float64, unit: "1", description: "MF1_deg / scale_deg (normalized)"}
  - {name: RF1, dtype: Float64, unit: "1", description: "RF1_deg / scale_deg (normalized)"}
  - {name: LF1, dtype: Float64, unit: "1", description: "LF1_deg / scale_deg (normalized)"}
  - {name: FF2, dtype: Float64, unit: "1", description: "FF2_deg / scale_deg (normalized)"}
  - {name: MF2, dtype: Float64, unit: "1", description: "MF2_deg / scale_deg (normalized)"}
  - {name: RF2, dtype: Float64, unit: "1", description: "RF2_deg / scale_deg (normalized)"}
  - {name: LF2, dtype: Float64, unit: "1", description: "LF2_deg / scale_deg (normalized)"}
  - {name: FF3, dtype: Float64, unit: "1", description: "FF3_deg / scale_deg (normalized)"}
  - {name: MF3, dtype: Float64, unit: "1", description: "MF3_deg / scale_deg (normalized)"}
  - {name: RF3, dtype: Float64, unit: "1", description: "RF3_deg / scale_deg (normalized)"}
  - {name: LF3, dtype: Float64, unit: "1", description: "LF3_deg / scale_deg (normalized)"}
  - {name: FF4, dtype: Float64, unit: "1", description: "FF4_deg / scale_deg (normalized)"}
  - {name: MF4, dtype: Float64, unit: "1", description: "MF4_deg / scale_deg (normalized)"}
  - {name: RF4, dtype: Float64, unit: "1", description: "RF4_deg / scale_deg (normalized)"}
  - {name: LF4, dtype: Float64, unit: "1", description: "LF4_deg / scale_deg (normalized)"}
  - {name: LF5, dtype: Float64, unit: "1", description: "LF5_deg / scale_deg (normalized)"}
  - {name: TH1, dtype: Float64, unit: "1", description: "TH1_deg / scale_deg (normalized)"}
  - {name: TH2, dtype: Float64, unit: "1", description: "TH2_deg / scale_deg (normalized)"}
  - {name: TH3, dtype: Float64, unit: "1", description: "TH3_deg / scale_deg (normalized)"}
  - {name: TH4, dtype: Float64, unit: "1", description: "TH4_deg / scale_deg (normalized)"}
  - {name: TH5, dtype: Float64, unit: "1", description: "TH5_deg / scale_deg (normalized)"}
  - {name: WR1, dtype: Float64, unit: "1", description: "WR1_deg / scale_deg (normalized)"}
  - {name: WR2, dtype: Float64, unit: "1", description: "WR2_deg / scale_deg (normalized)"}

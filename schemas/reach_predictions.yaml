table: reach_predictions
description: >
  End-point predictions of one reach model (stage train), one row per (protocol, fold, observed
  fraction, trial, split). Written to data/models/<model>/predictions.parquet; evaluate computes the
  thesis's errors (eq. 4.1, 4.2) from it, and the fusion models read traj_mlp's.
columns:
  - {name: model, dtype: String, unit: "", description: "model name (stages.models.registry.MODELS)"}
  - {name: protocol, dtype: String, unit: "", description: "split protocol of splits.json (seed or lpo)"}
  - {name: fold, dtype: String, unit: "", description: "fold name within the protocol (seed, lpo-<participant>)"}
  - {name: fraction, dtype: Float64, unit: "", description: "observed fraction of the reach the input saw (0.1 .. 1.0)"}
  - {name: session, dtype: String, unit: "", description: "session (recording) name"}
  - {name: trial, dtype: Int64, unit: "", description: "trial number within the session"}
  - {name: participant, dtype: String, unit: "", description: "participant id"}
  - {name: split, dtype: String, unit: "", description: "train or test (the row's role in this fold)"}
  - {name: pred_x, dtype: Float64, unit: m, description: "predicted reach end-point x, UR5 base_link"}
  - {name: pred_y, dtype: Float64, unit: m, description: "predicted end-point y, base_link"}
  - {name: pred_z, dtype: Float64, unit: m, description: "predicted end-point z, base_link"}
  - {name: label_x, dtype: Float64, unit: m, description: "tool0 x at reach end (the label), base_link"}
  - {name: label_y, dtype: Float64, unit: m, description: "label y, base_link"}
  - {name: label_z, dtype: Float64, unit: m, description: "label z, base_link"}

# reachcast pipeline (DESIGN.md). Each stage names exactly the params and code it depends on; the
# code deps cover the import closure of the module its cmd runs (tests/core/test_code_deps.py checks it).
stages:
  sample:
    cmd: python -m stages.cli simulate data/raw/sample --params params.yaml
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - stages/pipeline/sample.py
      - stages/sim
      - stages/io/writer.py
      - stages/io/msgdefs.py
      - stages/io/records.py
      - stages/io/roles.py
      - stages/kinematics
      - stages/core/geometry.py
      - stages/core/schema.py
      - stages/core/assets.py
      - stages/core/progress.py
      - .assets/face_landmarker.task
      - schemas/truth.yaml
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/outputs.py
      - stages/core/params.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/core/__init__.py
      - stages/io/__init__.py
    params:
      - sample
      - roles
    outs:
      - data/raw/sample

  # data/interim is an index and audit of each recording (per role: times, sizes, gaps, drops;
  # the trials; a manifest), not the feature stages' input: head_pose, hand_track, ee_labels and
  # glove read the recording itself (images and glove JSON are not in interim; for ee_labels,
  # re-reading costs 1.5 CPU-s per 446 MB session against 0.03 from joints.parquet, under 1 % of
  # a first run, and keeps `reachcast ee-labels REC` working on a bare recording). The datasets
  # read interim's trials and manifests.
  ingest:
    cmd: >-
      python -m stages.per_recording ingest --out data/interim --suffix ''
      --sections roles ingest
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - ${dataset.raw_dir}
      - stages/pipeline/ingest.py
      - stages/per_recording.py
      - stages/core
      - stages/io
      - schemas/joints.yaml
      - schemas/trials.yaml
      - schemas/glove_frames.yaml
      - schemas/image_index.yaml
      - schemas/camera_info.yaml
      - schemas/tf_static.yaml
      - stages/cli.py
      - stages/core/code_deps.py
    params:
      - dataset.raw_dir
      - roles
      - ingest
    outs:
      - data/interim:
          persist: true

  head_pose:
    cmd: >-
      python -m stages.per_recording head-pose --out data/features/head_pose
      --sections roles head_pose
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - ${dataset.raw_dir}
      - stages/pipeline/head_pose.py
      - stages/per_recording.py
      - stages/vision
      - stages/io
      - stages/core
      - .assets/face_landmarker.task
      - .assets/face_detection_full_range.tflite
      - schemas/head_pose.yaml
      - stages/cli.py
      - stages/core/code_deps.py
      - stages/runner.py
      - stages/camera/__init__.py
      - stages/camera/frames.py
      - stages/camera/stream.py
    params:
      - dataset.raw_dir
      - roles
      - head_pose
    outs:
      - data/features/head_pose:
          persist: true

  hand_track:
    cmd: >-
      python -m stages.per_recording hand-track --out data/features/hand_track
      --sections roles hand_track
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - ${dataset.raw_dir}
      - stages/pipeline/hand_track.py
      - stages/per_recording.py
      - stages/core
      - stages/vision
      - stages/io
      - schemas/hand_track.yaml
      - stages/cli.py
      - stages/core/code_deps.py
      - stages/runner.py
      - stages/camera/__init__.py
      - stages/camera/frames.py
      - stages/camera/stream.py
    params:
      - dataset.raw_dir
      - roles
      - hand_track
    outs:
      - data/features/hand_track:
          persist: true

  ee_labels:
    cmd: >-
      python -m stages.per_recording ee-labels --out data/features/ee
      --sections roles ee_labels
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - ${dataset.raw_dir}
      - stages/pipeline/ee_labels.py
      - stages/per_recording.py
      - stages/core
      - stages/kinematics
      - stages/io
      - schemas/ee.yaml
      - stages/cli.py
      - stages/core/code_deps.py
      - stages/runner.py
    params:
      - dataset.raw_dir
      - roles
      - ee_labels
    outs:
      - data/features/ee:
          persist: true

  glove:
    cmd: >-
      python -m stages.per_recording glove --out data/features/glove
      --sections roles glove
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - ${dataset.raw_dir}
      - stages/pipeline/glove.py
      - stages/per_recording.py
      - stages/core
      - stages/kinematics
      - stages/io
      - schemas/glove.yaml
      - stages/cli.py
      - stages/core/code_deps.py
      - stages/runner.py
    params:
      - dataset.raw_dir
      - roles
      - glove
    outs:
      - data/features/glove:
          persist: true

  reach_dataset:
    cmd: >-
      python -m stages.pipeline.reach_dataset --params params.yaml --interim data/interim
      --hand-track data/features/hand_track --head-pose data/features/head_pose
      --ee data/features/ee -o data/datasets/reach.parquet
      --metrics reports/metrics/reach_dataset.json
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/interim
      - data/features/hand_track
      - data/features/head_pose
      - data/features/ee
      - stages/pipeline/reach_dataset.py
      - stages/core/parallel.py
      - stages/core/progress.py
      - stages/core/trials.py
      - stages/core/timeseries.py
      - schemas/reach.yaml
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/outputs.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/core/__init__.py
      - stages/io/__init__.py
    params:
      - reach_dataset
    outs:
      - data/datasets/reach.parquet
    metrics:
      - reports/metrics/reach_dataset.json:
          cache: false

  motion_dataset:
    cmd: >-
      python -m stages.pipeline.motion_dataset --params params.yaml --interim data/interim
      --glove data/features/glove -o data/datasets/hand_motion.parquet
      --norm data/datasets/hand_motion.norm.json --metrics reports/metrics/motion_dataset.json
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/interim
      - data/features/glove
      - stages/pipeline/motion_dataset.py
      - stages/core/folds.py
      - stages/core/trials.py
      - stages/kinematics/rokoko.py
      - schemas/hand_motion.yaml
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/geometry.py
      - stages/core/outputs.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/core/timeseries.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/core/__init__.py
      - stages/io/__init__.py
      - stages/kinematics/__init__.py
    params:
      - motion_dataset
      - split
    outs:
      - data/datasets/hand_motion.parquet
      - data/datasets/hand_motion.norm.json
    metrics:
      - reports/metrics/motion_dataset.json:
          cache: false

  split:
    cmd: >-
      python -m stages.pipeline.split --params params.yaml --reach data/datasets/reach.parquet
      --motion data/datasets/hand_motion.parquet -o data/datasets/splits.json
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/datasets/reach.parquet
      - data/datasets/hand_motion.parquet
      - stages/pipeline/split.py
      - stages/core/folds.py
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/outputs.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/core/__init__.py
      - stages/io/__init__.py
    params:
      - split
    outs:
      - data/datasets/splits.json

  # LeRobot v3.0 (stages/export): the reach and hand_motion datasets with the cameras as video,
  # for LeRobotDataset(repo_id, root=...) and `dvc push`; README "Using the data in LeRobot"
  export_lerobot:
    cmd: >-
      python -m stages.pipeline.export_lerobot --params params.yaml lerobot
      --out data/export/lerobot --interim data/interim --features data/features
      --datasets data/datasets --metrics reports/metrics/export_lerobot.json
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core
      - stages/io
      - stages/camera
      - stages/export
      - stages/vision/__init__.py
      - stages/vision/lens.py
      - stages/kinematics/__init__.py
      - stages/kinematics/rokoko.py
      - stages/pipeline/export_lerobot.py
      - stages/cli.py
      - ${dataset.raw_dir}
      - data/interim
      - data/features/hand_track
      - data/features/head_pose
      - data/features/ee
      - data/datasets/reach.parquet
      - data/datasets/hand_motion.parquet
      - data/datasets/hand_motion.norm.json
    params:
      - dataset.raw_dir
      - roles
      - ee_labels.robot
      - export
    outs:
      - data/export/lerobot/reach
      - data/export/lerobot/hand_motion
    metrics:
      - reports/metrics/export_lerobot.json:
          cache: false

  train_reach:
    matrix:
      model: [gaze_mlp, traj_mlp, min_jerk]
    cmd: python -m stages.pipeline.train --model ${item.model} --params params.yaml
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/datasets/reach.parquet
      - data/datasets/splits.json
      - stages/pipeline/train.py
      - stages/models
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/geometry.py
      - stages/core/outputs.py
      - stages/core/parallel.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/kinematics/rokoko.py
      - stages/core/__init__.py
      - stages/io/__init__.py
      - stages/kinematics/__init__.py
      - stages/core/perf.py
    params:
      - train.seed
      - train.device
      - train.threads
      - train.reach
      - train.models.${item.model}
    outs:
      - data/models/${item.model}

  train_fusion:
    matrix:
      model: [fusion_mlp, fusion_mlp_oof]
    cmd: python -m stages.pipeline.train --model ${item.model} --params params.yaml
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/datasets/reach.parquet
      - data/datasets/splits.json
      - data/models/traj_mlp
      - stages/pipeline/train.py
      - stages/models
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/geometry.py
      - stages/core/outputs.py
      - stages/core/parallel.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/kinematics/rokoko.py
      - stages/core/__init__.py
      - stages/io/__init__.py
      - stages/kinematics/__init__.py
      - stages/core/perf.py
    params:
      - train.seed
      - train.device
      - train.threads
      - train.reach
      - train.models.traj_mlp
      - train.models.${item.model}
    outs:
      - data/models/${item.model}

  train_motion:
    matrix:
      model: [var, stable_var, gru, lstm, transformer]
    cmd: python -m stages.pipeline.train --model ${item.model} --params params.yaml
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/datasets/hand_motion.parquet
      - data/datasets/hand_motion.norm.json
      - data/datasets/splits.json
      - stages/pipeline/train.py
      - stages/models
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/geometry.py
      - stages/core/outputs.py
      - stages/core/parallel.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/kinematics/rokoko.py
      - stages/core/__init__.py
      - stages/io/__init__.py
      - stages/kinematics/__init__.py
      - stages/core/perf.py
    params:
      - train.seed
      - train.device
      - train.threads
      - train.motion
      - train.models.${item.model}
    outs:
      - data/models/${item.model}

  train_baseline:                 # parameter-free baselines: their "training" writes their config
    matrix:
      model: [last_point, zero_velocity, constant_velocity]
    cmd: python -m stages.pipeline.train --model ${item.model} --params params.yaml
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/datasets/splits.json
      - stages/pipeline/train.py
      - stages/models
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/geometry.py
      - stages/core/outputs.py
      - stages/core/parallel.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/kinematics/rokoko.py
      - stages/core/__init__.py
      - stages/io/__init__.py
      - stages/kinematics/__init__.py
      - stages/core/perf.py
    params:
      - train.seed
    outs:
      - data/models/${item.model}

  evaluate:
    matrix:
      model: [gaze_mlp, traj_mlp, fusion_mlp, fusion_mlp_oof, last_point, min_jerk,
              zero_velocity, constant_velocity, var, stable_var, gru, lstm, transformer]
    cmd: python -m stages.pipeline.evaluate --model ${item.model} --params params.yaml
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - data/models/${item.model}
      - data/datasets
      - stages/pipeline/evaluate.py
      - stages/models
      - stages/kinematics/shadow.py
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/geometry.py
      - stages/core/outputs.py
      - stages/core/parallel.py
      - stages/core/params.py
      - stages/core/schema.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/kinematics/rokoko.py
      - stages/core/perf.py
      - stages/core/__init__.py
      - stages/io/__init__.py
      - stages/kinematics/__init__.py
    params:
      - evaluate
    metrics:
      - reports/metrics/${item.model}.json:
          cache: false
    outs:
      - reports/plots/${item.model}

  report:
    cmd: python -m stages.pipeline.report --params params.yaml
    deps:
      - stages/__init__.py
      - stages/cpu.py
      - stages/core/environment.py
      - stages/core/code_deps.py
      - stages/pipeline/report.py
      - stages/report/inputs.py
      - stages/report/sections.py
      - stages/report/bench.py
      - stages/report/models.py
      - stages/report/forecast.py
      - stages/report/seeds.py
      - stages/report/difficulty.py
      - stages/report/session.py
      - stages/report/search.py
      - stages/report/provenance.py
      - stages/plots
      - reports/metrics
      - reports/plots
      - data/models
      - data/interim
      - data/features
      - data/datasets
      - reports/bench.json
      - reports/search
      - stages/cli.py
      - stages/core/errors.py
      - stages/core/interrupts.py
      - stages/core/reading.py
      - stages/core/outputs.py
      - stages/core/params.py
      - stages/core/timeseries.py
      - stages/core/trials.py
      - stages/io/base.py
      - stages/io/decode.py
      - stages/io/records.py
      - stages/core/__init__.py
      - stages/io/__init__.py
      - stages/report/__init__.py
    params:
      - report
    outs:
      - reports/index.html
      - reports/sessions

plots:
  - reports/plots/traj_mlp/error_vs_fraction.json:
      template: scatter
      x: fraction
      y: mean_cm
  - reports/plots/traj_mlp/loss.json:
      x: epoch
      y: train
  - reports/plots/gru/mae_vs_horizon.json:
      template: scatter
      x: horizon_ms
      y: mae_deg

# reachcast pipeline (DESIGN.md). Each stage names exactly the params and code it depends on.
stages:
  sample:
    cmd: python -m stages.cli simulate data/raw/sample --params params.yaml
    deps:
      - stages/sample.py
      - stages/sim
      - stages/io/writer.py
      - stages/io/msgdefs.py
      - stages/kinematics
    params:
      - sample
    outs:
      - data/raw/sample

  ingest:
    cmd: >-
      python -m stages.per_recording ingest --out data/interim --suffix ''
      --sections roles ingest --code stages/ingest.py stages/io
    deps:
      - ${dataset.raw_dir}
      - stages/ingest.py
      - stages/per_recording.py
      - stages/io
      - schemas/joints.yaml
      - schemas/trials.yaml
      - schemas/glove_frames.yaml
      - schemas/image_index.yaml
      - schemas/camera_info.yaml
      - schemas/tf_static.yaml
    params:
      - dataset.raw_dir
      - roles
      - ingest
    outs:
      - data/interim:
          persist: true

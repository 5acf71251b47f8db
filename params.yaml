# reachcast parameters: one section per stage; dvc.yaml names the keys each stage reads.
dataset:
  raw_dir: data/raw/sample   # the recordings to process: the generated sample, or your own folder

roles:                       # topic name per role (DESIGN.md, "Recordings and topics")
  face_image: /camera_a/image/compressed
  face_info: /camera_a/camera_info
  hand_image: /camera_b/image/compressed
  hand_info: /camera_b/camera_info
  joints: /joint_states
  glove: /glove/rokoko
  trials: /trial
  tf_static: /tf_static
  time_source: header        # header: header stamp where present; log: log time

ingest:
  gap_factor: 3.0            # an interval longer than gap_factor x the median period counts as a gap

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

head_pose:                   # stages/head_pose.py (HeadPoseParams)
  workers: 0                 # worker processes; 0: every core
  chunk_frames: 32           # frames per task; tracking restarts per chunk (output independent of workers)
  track_score: 0.5           # FaceMesh face score below which tracking is lost and the detector runs
  detect_score: 0.6          # BlazeFace detection score threshold
  jump_deg: 15.0             # temporal-consistency flag threshold, degrees from the neighbours' median
  jump_window: 2             # neighbours on each side for the jump test
  neutral: first_seconds     # first_seconds | before_first_trial | none
  neutral_window_s: 2.0      # calibration window length for first_seconds
  intrinsics: null           # [fx, fy, cx, cy] px, used only when the recording has no CameraInfo

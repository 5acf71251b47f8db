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

reach_dataset:               # stages/reach_dataset.py (ReachParams); times s, speeds m/s, positions m
  n_points: 20               # N trajectory points per observed part (thesis 4.1.2: 20; 4.2.2: 190)
  fractions: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]  # observed fractions of each reach
  session_regex: ""          # only sessions whose name matches (re.search); "" = every reaching session
  participant_separator: "-" # participant = the session name before this ("p01-reach" -> "p01")
  participants: {}           # session -> participant overrides for names that do not follow the rule
  onset_speed_mps: 0.1       # a movement starts where hand speed rises above this
  stop_speed_mps: 0.1        # and stops where it falls below this
  min_peak_speed_mps: 0.25   # a movement must reach this peak speed
  min_duration_s: 0.3        # shorter movements are ignored
  merge_gap_s: 0.15          # movements closer than this are one (corrective sub-movements)
  speed_lam: 1.0e-4          # smoothing of the spline the speed is taken from (s^3)
  speed_grid_s: 0.005        # grid the speed is evaluated on
  max_gap_s: 0.5             # hand-detection gaps longer than this split the track
  refine: minimum_jerk       # minimum_jerk: refit onset/stop by a minimum-jerk fit; none: threshold crossings
  refine_pad_s: 0.3          # the fit sees the movement padded by this on each side
  spline_lam: 1.0e-5         # smoothing of the trajectory spline (s^3; make_smoothing_spline lam)
  context_s: 0.1             # hand samples this long before onset also steady the fit (past only)
  hand_edge_tolerance_s: 0.07  # a fraction needs hand samples within this of its start and end
  gaze_tolerance_s: 0.05     # as-of tolerance of the head pose at onset
  gaze_drop_jumps: true      # ignore head poses flagged as jumps
  gaze_window_s: 0.5         # mean head pose over [onset - this, onset]
  min_gaze_samples: 3        # fewest valid head poses in that window
  label_tolerance_s: 0.02    # as-of tolerance of tool0 at the reach end
  robot_still_m: 0.005       # tool0 farther than this from the label during the reach: robot_moved

split:                       # stages/split.py (SplitParams); keys "{session}/{trial}", "{session}/{pose}/{repetition}"
  seed: 0                    # every fold draws from a generator seeded by (seed, protocol, fold)
  reach_seed_train: 300      # thesis 5: 300 trials train ...
  reach_seed_test: 30        # ... and 30 test; the test share 30/330 is kept for any data size
  motion_fractions: [0.6, 0.2, 0.2]  # report 4.4: train/val/test at random over repetitions
  motion_poses: [1, 2, 3, 4, 5]      # seed folds over poses {1}, {1,2}, ..., {1..5} (report Fig. 6)
  motion_lpo_val_fraction: 0.2       # leave-one-participant-out: validation share of the others

ee_labels:                   # stages/ee_labels.py (EeParams); tool0 in base_link, metres
  check_limits: true         # drop joint states with a joint outside the URDF's position limits

glove:                       # stages/glove.py (GloveParams); angles in degrees, times in ns
  hand: right                # which glove hand maps to the Shadow Hand: right | left
  actor: ""                  # Rokoko actor name to read; "" = the first actor of each frame
  norm_tol: 1.0e-3           # a quaternion whose norm is further than this from 1 drops the frame
  input_rate_hz: 100.0       # glove stream rate: frames are interpolated onto this grid first
  output_rate_hz: 10.0       # output grid (report: 10 fps); input_rate_hz / output_rate_hz must be an integer
  max_gap_s: 0.05            # a gap between frames longer than this splits the series into segments
  scale_deg: 360.0           # normalized = degrees / scale_deg (the report divides by 360)

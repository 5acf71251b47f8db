# reachcast parameters: what to process and how to run it, then one section per stage in
# pipeline order (dvc.yaml's); dvc.yaml names the keys each stage reads.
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
  tf: /tf                    # tf2_msgs/TFMessage over time: camera poses not in /tf_static
  time_source: header        # header: header stamp where present; log: log time

cluster:                     # stages/core/executor.py (ClusterParams): where per-recording stages run; in no stamp, no dvc.yaml params (outputs do not depend on it)
  executor: local            # local: this machine, recordings side by side | ray: one Ray task per recording (pip install -e '.[ray]')
  ray_address: auto          # ray: the head's host:port; auto: the cluster `ray start --head` made on this machine
  max_retries: 3             # ray: re-runs of a task whose worker process or node died
  cores: 0                   # local: cores the recordings and their frame workers share; 0: every core
  connect_timeout_s: 10.0    # ray: an unreachable head is an error after this many seconds

sample:                      # the simulated sample recordings (stage sample, DESIGN.md "sample")
  preset: lab                # lab: the effects in `lab` below (a sample as hard as a lab); clean: none
  seed: 20240611
  participants: 5
  trials: 330                # reaching trials in all (the thesis), split evenly over participants
  poses: 5                   # the report's poses, each repeated `repetitions` times per participant
  repetitions: 5
  workers: 0                 # worker processes; 0 = one per CPU core (results do not depend on it)
  start_unix_s: 1718000000   # session clock origin (2024-06-10)
  fps: 30.0                  # both cameras, 640x480 JPEG
  joint_rate_hz: 125.0       # UR5 joint states
  glove_rate_hz: 100.0       # Rokoko frames
  jpeg_quality: 85
  marker_id: 7               # cv2.aruco DICT_4X4_50 id on the back of the glove
  marker_size_m: 0.05        # side of the marker's black square
  noise_sigma: 2.0           # sensor noise, grey levels
  exposure_s: 0.008          # shutter time (motion blur = image speed x exposure)
  robot_moved_fraction: 0.03 # trials in which the robot moves during the reach
  corrective_fraction: 0.15  # other trials with a corrective sub-movement
  small: {participants: 2, trials: 6, poses: 2, repetitions: 2}   # --small, for tests
  lab:                       # the lab preset (stages/sim/lab.py, effects.py); truth/ records each effect
    frame_drop_fraction: 0.02  # camera frames never written (USB cameras under load: 1-3 %)
    frame_drop_burst: 1.5      # mean length of a run of dropped frames
    stamp_jitter_ms: 2.0       # camera header stamps, 1 sigma (driver stamps on receipt, not exposure)
    joint_jitter_ms: 0.4       # JointState period jitter at 125 Hz, 1 sigma (UR CB3 RTDE via the ROS driver)
    glove_gaps_per_min: 2.0    # Rokoko stream dropouts (Wi-Fi/UDP) per minute
    glove_gap_s: [0.1, 0.8]    # their length range, s
    occluded_reach_fraction: 0.3  # reaches in which an arm passes between camera-b and the marker
    occlusion_s: [0.15, 0.5]   # occlusion length range, s
    turned_reach_fraction: 0.2 # reaches in which the hand rolls the marker away from camera-b
    turn_deg: [65.0, 85.0]     # marker normal from vertical then (ArUco fails past ~60-70 deg of view)
    far_gaze_deg: 20.0         # a target is "far" from this |gaze yaw| on
    far_yaw_fraction: 0.5      # far-target reaches in which the head turns past 45 deg (large gaze
                               #   shifts are mostly head: Freedman & Sparks 1997)
    far_yaw_deg: [55.0, 70.0]  # world head yaw range in those reaches, deg
    light_drift: 0.06          # slow illumination gain drift, 1 sigma (daylight, auto gain)
    light_offset: 3.0          # slow black-level drift, grey levels, 1 sigma
    light_steps_per_min: 0.5   # lights switched / blinds moved, per minute
    light_step: 0.25           # relative size of such a step
    flicker_depth: 0.3         # percent flicker / 100 (magnetic-ballast fluorescent: 20-40 %, IEEE 1789-2015)
    mains_hz: 50.0             # light flickers at 100 Hz: aliased to 10 Hz at 30 fps
    exposure_s: 0.016          # shutter (replaces exposure_s): indoor auto exposure ~1/60 s; ~7 px blur at peak speed
    speed_sigma: 0.15          # log-normal spread of the participants' reach speed
    reach_s: [0.6, 1.8]        # reach duration clip range, s (clean: 0.8-1.4)
    curvature: [0.02, 0.12]    # path bulge / path length per participant (curved reaches: Atkeson & Hollerbach 1985)
    corrective: [0.05, 0.35]   # share of further reaches with an added correction, per participant
    marker_max_view_deg: 60.0  # truth: the marker is "visible" up to this view angle (also in clean)
    face_max_yaw_deg: 45.0     # truth: the face is "visible" up to this |head yaw| (also in clean)

ingest:
  gap_factor: 3.0            # an interval longer than gap_factor x the median period counts as a gap

head_pose:                   # stages/pipeline/head_pose.py (HeadPoseParams)
  workers: 0                 # worker processes; 0: every core
  chunk_frames: 64           # frames per task; tracking restarts per chunk (output independent of workers)
  landmark_batch: 4          # chunks tracked side by side per task, their crops one model batch (same results)
  track_score: 0.5           # FaceMesh face score below which tracking is lost and the detector runs
  detect_score: 0.6          # BlazeFace detection score threshold
  jump_deg: 15.0             # temporal-consistency flag threshold, degrees from the neighbours' median
  jump_window: 2             # neighbours on each side for the jump test
  neutral: before_first_trial  # neutral pose = median before the first /trial start (else first_seconds) | first_seconds | none
  neutral_window_s: 2.0      # first_seconds window length (also the fallback), seconds
  camera_frame: camera_a_optical  # the face camera's frame in /tf_static or /tf
  base_frame: base_link      # the camera's pose in this frame goes to metrics (angles stay camera-frame)
  extrinsics: null           # {translation: [x, y, z] m, rotation_xyzw: [x, y, z, w]}: camera_frame in base_frame, used without /tf_static or /tf
  intrinsics: null           # [fx, fy, cx, cy] px, used only when the recording has no CameraInfo
  focal_range: [0.1, 20.0]   # plausible fx, fy as multiples of max(width, height) px (157 to 3 deg of view); else error
  max_image_pixels: 16777216 # 4096 x 4096: a frame whose header says more is dropped (image_too_large), never decoded
  runtime: auto              # models on auto (OpenVINO, else cv2.dnn: the fastest that can be pinned to one CPU level; LiteRT too when REACHCAST_PORTABLE=0) | cv2 | litert (its bytes depend on the CPU) | openvino (error if not installed)

hand_track:                  # stages/pipeline/hand_track.py (HandTrackParams)
  workers: 0                 # worker processes; 0: every core
  chunk_frames: 16           # frames per task sent to a worker
  dictionary: DICT_4X4_50    # cv2.aruco predefined dictionary: DICT_{4,5,6,7}X{n}_{50,100,250,1000}, DICT_ARUCO_ORIGINAL, DICT_APRILTAG_{16h5,25h9,36h10,36h11}, DICT_ARUCO_MIP_36h12
  marker_id: 7               # the glove's marker id
  marker_size_m: 0.05        # side of the marker's black square, metres
  edge_refine: true          # re-fit corners from the four edges after cornerSubPix (removes ~0.3 px inward bias); boards: every marker, and ChArUco saddles in a tenth-of-a-square window
  roi_search: true           # search near the previous frame's marker first, then the whole frame
  board: null                # null: one marker (marker_id, marker_size_m). A board on the glove instead: {type: grid | charuco,
                             #   squares_x, squares_y, square_length_m (grid: marker pitch; charuco: square side), marker_length_m,
                             #   first_id (default 0; or ids: [...]), point_m: [x, y, z] (default null = the board's centre)}.
                             #   Reported x, y, z is then point_m in the board frame (origin top-left outer corner, x right,
                             #   y down, z into the board), solved from every seen marker corner (grid) or chessboard corner (charuco)
  camera_frame: camera_b_optical  # the hand camera's frame in /tf_static or /tf
  base_frame: base_link      # output frame
  extrinsics: null           # {translation: [x, y, z] m, rotation_xyzw: [x, y, z, w]}: camera_frame in base_frame, used without /tf_static or /tf
  max_speed_m_s: 3.0         # hand speed above this between accepted points is an outlier
  jump_tolerance_m: 0.03     # measurement-noise allowance on top of the speed limit, metres
  reanchor_frames: 5         # this many mutually consistent rejected points restart the filter
  intrinsics: null           # [fx, fy, cx, cy] px, used only when the recording has no CameraInfo
  focal_range: [0.1, 20.0]   # plausible fx, fy as multiples of max(width, height) px (157 to 3 deg of view); else error
  max_image_pixels: 16777216 # 4096 x 4096: a frame whose header says more is dropped (image_too_large), never decoded

ee_labels:                   # stages/pipeline/ee_labels.py (EeParams); tool0 in base_link, metres
  check_limits: true         # drop joint states with a joint outside the URDF's position limits
  robot: ur5                 # ur3 | ur5 | ur10 (example-robot-data's URDFs) | path/to/arm.urdf
  ee_frame: tool0            # URDF frame whose origin is the end-effector position
  base_frame: base_link      # URDF frame positions are expressed in (hand_track.base_frame's)
  joint_prefix: ""           # JointState names = joint_prefix + URDF joint names, e.g. "ur_"

glove:                       # stages/pipeline/glove.py (GloveParams); angles in degrees, times in ns
  hand: right                # which glove hand maps to the Shadow Hand: right | left
  actor: ""                  # Rokoko actor name to read; "" = the first actor of each frame
  norm_tol: 1.0e-3           # a quaternion whose norm is further than this from 1 drops the frame
  input_rate_hz: 100.0       # glove stream rate: frames are interpolated onto this grid first
  output_rate_hz: 10.0       # output grid (report: 10 fps); input_rate_hz / output_rate_hz must be an integer
  max_gap_s: 0.05            # a gap between frames longer than this splits the series into segments
  scale_deg: 360.0           # normalized = degrees / scale_deg (the report divides by 360)

reach_dataset:               # stages/pipeline/reach_dataset.py (ReachDatasetParams); times s, speeds m/s, positions m
  n_points: 20               # N trajectory points per observed part (thesis 4.1.2: 20; 4.2.2: 190)
  hand_max_reproj_px: null   # leave out marker detections with a larger reprojection error (px); null: keep all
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
  max_gap_s: 0.8             # hand-detection gaps up to this are bridged (speed cut, trajectory spline); longer ones split the track, and a fraction spanning one has no row
  refine: minimum_jerk       # minimum_jerk: refit onset/stop by a minimum-jerk fit; none: threshold crossings
  refine_pad_s: 0.5          # the fit sees the movement padded by this on each side
  max_submovements: 2        # 1: one minimum-jerk reach; 2: also fit a corrective sub-movement
  submovement_gain: 30.0     # keep the corrective sub-movement when its F statistic exceeds this
  min_submovement_m: 0.02    # and each sub-movement moves the hand at least this far
  spline_lam: 1.0e-5         # smoothing of the trajectory spline (s^3; make_smoothing_spline lam)
  context_s: 0.1             # hand samples this long before onset also steady the fit (past only)
  hand_edge_tolerance_s: 0.07  # the spline is extrapolated at most this past the first/last sample (then held); gaps longer than this count in gap_s; the marker seen within this of the end: end_source hand
  gaze_tolerance_s: 0.05     # as-of tolerance of the head pose at onset
  gaze_drop_jumps: true      # ignore head poses flagged as jumps
  gaze_window_s: 0.5         # mean head pose over [onset - this, onset]
  min_gaze_samples: 3        # fewest valid head poses in that window
  label_tolerance_s: 0.02    # as-of tolerance of tool0 at the reach end
  robot_still_m: 0.005       # tool0 farther than this from the label during the reach: robot_moved
  workers: 0                 # worker processes the sessions are built in; 0: every core (the table does not depend on it)

motion_dataset:              # stages/pipeline/motion_dataset.py (MotionDatasetParams)
  normalization: divide360   # divide360 (the report's) | zscore (fitted on the training split of zscore_fold)
  zscore_fold: seed/poses1-5 # protocol/fold of the split params whose training repetitions fit the z-score
  min_steps: 2               # repetitions with fewer 10 fps samples are dropped (counted)
  session_regex: ""          # only sessions whose name matches (re.search); "" = every poses session
  participant_separator: "-" # participant = the session name before this ("p01-poses" -> "p01")
  participants: {}           # session -> participant overrides

split:                       # stages/pipeline/split.py (SplitParams); keys "{session}/{trial}", "{session}/{pose}/{repetition}"
  seed: 0                    # every fold draws from a generator seeded by (seed, protocol, fold)
  reach_seed_train: 300      # thesis 5: 300 trials train ...
  reach_seed_test: 30        # ... and 30 test; the test share 30/330 is kept for any data size
  motion_fractions: [0.6, 0.2, 0.2]  # report 4.4: train/val/test at random over repetitions
  motion_poses: [1, 2, 3, 4, 5]      # seed folds over poses {1}, {1,2}, ..., {1..5} (report Fig. 6)
  motion_lpo_val_fraction: 0.2       # leave-one-participant-out: validation share of the others

train:                       # stages/pipeline/train.py (TrainParams); one subsection per model of the DVC matrix
  seed: 0                    # every fit's seed is derived from (seed, model, member)
  device: auto               # auto: cuda when present, else cpu | cpu | cuda
  threads: 1                 # torch CPU threads per process (the same count gives the same weights)
  reach:
    protocols: [seed, lpo]   # splits.json reach protocols: thesis 300/30 random, leave one participant out
    gaze: onset              # onset: head pose at reach onset | mean: averaged before onset
    oof_folds: 2             # fusion_mlp_oof: K-fold cross-fitted trajectory predictions (no label leak)
    workers: 2               # processes the (protocol, fold, fraction) members are split over on CPU
  motion:
    protocols: [seed]        # splits.json motion protocols: seed = poses 1, 1-2, ..., 1-5 at 60/20/20; lpo optional
    workers: 2               # processes the settings are trained in on CPU
  models:
    gaze_mlp:                # thesis 4.2.1 / 5.1.1: 3 -> 10,20,25,15,10,5 -> 3
      hidden: [10, 20, 25, 15, 10, 5]
      activation: tanh
      lr: 0.0025
      epochs: 1500           # at most (the thesis: always 1500)
      batch_size: 0          # 0: full batch (the thesis does not say)
      patience: 100          # early stopping on a held-out tenth of the training trials (0: the thesis, 1500 epochs)
      standardize: true      # z-score inputs and labels on the training set (not in the thesis)
      val_fraction: 0.1      # seeded share of each member's training trials for early stopping
      relative: false        # no anchor point in gaze input
    traj_mlp:                # thesis 4.2.2: 3N -> 350,200,75,25,5 -> 3
      hidden: [350, 200, 75, 25, 5]
      activation: tanh
      lr: 0.0025
      epochs: 1500           # at most (the thesis: always 1500)
      batch_size: 0
      patience: 100          # early stopping on a held-out tenth of the training trials (0: the thesis, 1500 epochs)
      standardize: true
      val_fraction: 0.1      # seeded share of each member's training trials for early stopping
      relative: true         # inputs and label relative to the last observed point (false: the thesis)
    fusion_mlp:              # thesis 4.2.3: (gaze, traj_mlp training-set prediction) 6 -> 15,30,50,25,10,5 -> 3
      hidden: [15, 30, 50, 25, 10, 5]
      activation: tanh
      lr: 0.003
      epochs: 1500           # at most (the thesis: always 1500)
      batch_size: 0
      patience: 100          # early stopping on a held-out tenth of the training trials (0: the thesis, 1500 epochs)
      standardize: true
      val_fraction: 0.1      # seeded share of each member's training trials for early stopping
      relative: true         # label as an offset from the trajectory MLP's prediction (false: the thesis)
    fusion_mlp_oof:          # as fusion_mlp, trained on out-of-fold trajectory predictions
      hidden: [15, 30, 50, 25, 10, 5]
      activation: tanh
      lr: 0.003
      epochs: 1500           # at most (the thesis: always 1500)
      batch_size: 0
      patience: 100          # early stopping on a held-out tenth of the training trials (0: the thesis, 1500 epochs)
      standardize: true
      val_fraction: 0.1      # seeded share of each member's training trials for early stopping
      relative: true         # as fusion_mlp
    min_jerk:
      t_max_s: 3.0           # longest reach duration the fit may choose, s
      grid: 60               # durations tried before the joint least-squares refinement
    var:                     # report 5.1.2 best linear: lag 1, lr ~0.032; 150 epochs (report 5)
      lag: 1
      lr: 0.032
      epochs: 150
      batch_size: 5
      patience: 0
      bias: false            # eq. 1 has no intercept
      init_gain: 0.5
      rho_max: 0.99          # unused by var
    stable_var:              # report best stable linear: lag 2, lr ~0.079
      lag: 2
      lr: 0.079
      epochs: 150
      batch_size: 5
      patience: 0
      bias: false
      init_gain: 0.5
      rho_max: 0.99          # sum of lag spectral norms < rho_max, hence spectral radius < 1
    gru:                     # report best GRU: hidden 32, 2 layers, lr ~0.00078, dropout ~0.035; 500 epochs
      hidden: 32
      layers: 2
      lr: 0.00078
      dropout: 0.035
      epochs: 500
      batch_size: 5
      patience: 50           # early stopping on validation L1 (0 reproduces the report's fixed 500)
      residual: true         # read-out predicts the change from the last step
    lstm:                    # report best LSTM: hidden 48, 1 layer, lr ~0.00027, no dropout
      hidden: 48
      layers: 1
      lr: 0.00027
      dropout: 0.0
      epochs: 500
      batch_size: 5
      patience: 50
      residual: true
    transformer:             # a small encoder over the last second (report 6.2 direction)
      context: 10
      d_model: 32
      heads: 4
      layers: 1
      ff: 64
      dropout: 0.0
      lr: 0.001
      epochs: 150
      batch_size: 5
      patience: 20
      residual: true

evaluate:                    # stages/pipeline/evaluate.py (EvalParams)
  seed: 0                    # bootstrap resampling seed
  bootstrap: 1000            # bootstrap resamples of the per-trial distances
  ci: 0.95                   # interval level
  horizon: 5                 # roll-out steps: 100 .. 500 ms at 10 fps
  first_origin: 9            # forecasts start once 10 steps (1 s) are seen, the same for every model
  latency_repeats: 2000      # timed single steps (batch 1, CPU); 0: skip
  fingertips: true           # fingertip error through the Shadow Hand DH kinematics (report 6.1.2)
  gap_free_s: 0.07           # reach difficulty: a trial whose longest marker gap is at most this (s) was never lost
  head_turned_deg: 45.0      # reach difficulty: |head yaw at onset| past this (deg): head turned

export:                      # stages/pipeline/export_lerobot.py (ExportParams): data/export/lerobot/{reach,hand_motion}
  fps: 30                    # reach frame rate: every stream resampled onto an exact 1/fps grid (hand_motion keeps the glove's 10 fps)
  codec: av1                 # av1 (SVT-AV1, LeRobot's default) | h264 (libx264, no B-frames)
  crf: 30                    # constant rate factor (lower: better and larger); LeRobot's default 30
  preset: 12                 # av1: SVT-AV1 preset 0 (slowest) .. 13; h264: 0 (ultrafast) .. 8 (veryslow)
  gop: 2                     # frames between keyframes (LeRobot's 2: a random frame decodes at once)
  downscale: 1               # 1: full size; 2: half width and height (area average); up to 8
  session_regex: ""          # only sessions whose name matches (re.search); "" = every session
  tolerance_s: 0.025         # a joint state, marker or head pose farther than this from a grid time is NaN there
  max_frame_gap_s: 0.2       # an episode whose nearest camera frame is farther from some grid time is dropped (camera_gap)
  workers: 0                 # processes encoding video keys side by side; 0: every core (bytes do not depend on it)

report:                      # stages/pipeline/report.py (ReportParams): reports/index.html
  title: reachcast report
  table_fraction: 1.0        # observed fraction of the Table 5.1 comparison (the thesis used complete reaches)
  max_scatter_points: 300    # test end-points drawn per 3D figure (first N in evaluate's order)
  max_diff_rows: 200         # changed metrics listed per model by `reachcast report --against REV`
  thesis_columns:            # our model -> the thesis's Table 5.1 column it reproduces
    gaze_mlp: Gaze-EE
    traj_mlp: Traj-EE
    fusion_mlp: Gaze, Traj-EE
    fusion_mlp_oof: Gaze, Traj-EE
  report_columns:            # our model -> the seed report's Table 3 column it reproduces
    var: Linear
    stable_var: Stable Linear

table: reach
description: >
  Reach dataset (stage reach_dataset), one row per (trial, observed fraction). The observed part of
  the hand trajectory [onset, onset + fraction * duration] is resampled to N points equally spaced
  in time with a cubic smoothing spline (scipy make_smoothing_spline, lam = reach_dataset.spline_lam
  in s^3, fitted only to samples up to the end of the observed part). Marker gaps up to
  reach_dataset.max_gap_s are bridged by the spline (gap_s, samples, staleness_s say how much); a
  row that cannot be built is left out and counted in the metrics by reason and fraction. Per
  trial (repeated on its rows): where the end came from, and how hard the recording is (from the
  recording alone). Keys: "{session}/{trial}".
columns:
  - {name: session, dtype: String, unit: "", description: "session (recording) name"}
  - {name: participant, dtype: String, unit: "", description: "participant id (part of the session name before the separator, or reach_dataset.participants)"}
  - {name: trial, dtype: Int64, unit: "", description: "trial number (from /trial events; 1.. in order when cut from hand speed)"}
  - {name: fraction, dtype: Float64, unit: "", description: "observed fraction of the reach duration (0.1, 0.2, ..., 1.0)"}
  - {name: n_points, dtype: Int64, unit: "", description: "N, the number of trajectory points (reach_dataset.n_points)"}
  - {name: traj, dtype: "List[Float64]", unit: m, description: "observed hand trajectory, 3N values point-major (x1,y1,z1,x2,...), UR5 base_link; point i at t = i*t_obs_s/(N-1) after onset"}
  - {name: t_obs_s, dtype: Float64, unit: s, description: "observed duration, fraction * (end_ns - onset_ns)"}
  - {name: gap_s, dtype: Float64, unit: s, description: "total length of the marker gaps longer than reach_dataset.hand_edge_tolerance_s in [onset, onset + t_obs_s] (the edges included): the time the spline bridged or held"}
  - {name: samples, dtype: Int64, unit: "", description: "valid hand samples in [onset, onset + t_obs_s]"}
  - {name: staleness_s, dtype: Float64, unit: s, description: "time from the last valid hand sample to onset + t_obs_s (points after the last sample + hand_edge_tolerance_s hold that position)"}
  - {name: gaze_roll, dtype: Float64, unit: deg, description: "head roll at reach onset (nearest valid head pose within reach_dataset.gaze_tolerance_s), neutral-offset corrected"}
  - {name: gaze_pitch, dtype: Float64, unit: deg, description: "head pitch at reach onset, neutral-offset corrected"}
  - {name: gaze_yaw, dtype: Float64, unit: deg, description: "head yaw at reach onset, neutral-offset corrected"}
  - {name: gaze_mean_roll, dtype: Float64, unit: deg, description: "mean head roll over [onset - reach_dataset.gaze_window_s, onset]"}
  - {name: gaze_mean_pitch, dtype: Float64, unit: deg, description: "mean head pitch over the window before onset"}
  - {name: gaze_mean_yaw, dtype: Float64, unit: deg, description: "mean head yaw over the window before onset"}
  - {name: label_x, dtype: Float64, unit: m, description: "tool0 x at reach end (nearest joint state within reach_dataset.label_tolerance_s), base_link"}
  - {name: label_y, dtype: Float64, unit: m, description: "tool0 y at reach end, base_link"}
  - {name: label_z, dtype: Float64, unit: m, description: "tool0 z at reach end, base_link"}
  - {name: robot_moved, dtype: Boolean, unit: "", description: "tool0 was more than reach_dataset.robot_still_m from the label at some time during the reach"}
  - {name: onset_ns, dtype: Int64, unit: ns, description: "reach onset"}
  - {name: end_ns, dtype: Int64, unit: ns, description: "reach end"}
  - {name: end_source, dtype: String, unit: "", description: "what told the reach's end: hand (marker seen within hand_edge_tolerance_s of it), minimum_jerk (marker lost at the end; the fit's end), trial_end (the trial's end event), label_arrival (tool0 came to rest after the last hand sample)"}
  - {name: longest_gap_s, dtype: Float64, unit: s, description: "difficulty: longest time in [onset, end] without a valid marker sample, the edges included"}
  - {name: marker_share, dtype: Float64, unit: "", description: "difficulty: share of the camera-b frames (hand-track rows) in [onset, end] with a valid marker"}
  - {name: lost_at_end, dtype: Boolean, unit: "", description: "difficulty: no valid marker sample within hand_edge_tolerance_s of the reach end"}
  - {name: face_lost, dtype: Boolean, unit: "", description: "difficulty: a head-pose frame without a face in [onset - gaze_window_s, end] (head yaw at onset is gaze_yaw)"}

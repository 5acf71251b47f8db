"""Export reachcast's datasets to other ecosystems' formats (LeRobot v3.0), with pyarrow and PyAV.

Modules:
- `grid`: Resample a session onto an exact 1/fps grid: nearest sample, repeats and drops counted.
- `video`: Encode RGB frames into an MP4 with PyAV at fixed settings (the same bytes on re-run).
- `cameras`: Fetch a camera's chosen frames from a recording and encode one video key's files.
- `stats`: LeRobot's per-feature statistics (min, max, mean, std, count, quantiles) and their sum.
- `layout`: Write the LeRobot v3.0 folder: info.json, data and episodes parquet, tasks, stats.
- `episodes`: Build the reach and hand_motion episodes (per-frame arrays) from reachcast's tables.
"""

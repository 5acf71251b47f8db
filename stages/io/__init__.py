"""The only code that opens recordings. Entry points: `reader.open_recording(path)` (MCAP, rosbag2,
ROS 1) giving `records` types; `writer.RecordingWriter`; `roles.Roles` and `roles.message_time`.

Modules:
- `bags`: Read rosbag2 bags (sqlite3 .db3 and .mcap storage, split or not); ROS 1 is in ros1file.
- `base`: What every opened recording offers: channels, raw messages, decoded records, salvage
  notes.
- `chunks`: Decompress one chunk within a memory budget, and merge chunks' messages into log-time
  order.
- `decode`: Decode serialized ROS messages (ROS 2 CDR, ROS 1, JSON) of the known types into records.
- `foxglove`: Foxglove messages (foxglove-schemas-protobuf) and a deterministic MCAP writer for
  them.
- `mcapfile`: Read MCAP files record by record: indexed in log-time order, or streamed, salvaging
  damage.
- `msgdefs`: ROS 2 message definition texts (the concatenated .msg form MCAP's ros2msg schemas
  carry).
- `reader`: Open any recording: MCAP file, rosbag2 folder or storage file (.db3, .mcap), ROS 1 .bag.
- `records`: Typed message records: all the rest of reachcast sees of a recording. Times are int64
  ns.
- `roles`: Topic roles: which topic of a recording plays which part (params.yaml `roles`).
- `ros1file`: Read ROS 1 v2.0 bags chunk by chunk: a damaged chunk is skipped and counted, never
  fatal.
- `writer`: Write MCAP recordings (profile "ros2") holding real ROS 2 CDR messages built from
  records.
"""

__all__ = [
    "bags", "base", "chunks", "decode", "foxglove", "mcapfile", "msgdefs", "reader", "records",
    "roles", "ros1file", "writer",
]

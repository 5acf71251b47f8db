table: ee
description: >
  UR5 tool0 position per joint state (stage ee_labels), sorted by time, one row per usable
  JointState. Forward kinematics of example-robot-data's UR5 URDF (stages/kinematics/ur5.py);
  positions are the tool0 origin in the URDF base_link frame (the frame /tf_static uses; the DH
  base turned by pi about z), metres. Joints are matched by name; states with a NaN, infinite or
  out-of-limit joint value, or a duplicate time, are dropped and counted in OUT.metrics.json.
columns:
  - {name: time_ns, dtype: Int64, unit: ns, description: "time of the joint state (header stamp or log time, per roles.time_source)"}
  - {name: x, dtype: Float64, unit: m, description: "tool0 x in base_link"}
  - {name: y, dtype: Float64, unit: m, description: "tool0 y in base_link"}
  - {name: z, dtype: Float64, unit: m, description: "tool0 z in base_link"}
  - {name: shoulder_pan_joint, dtype: Float64, unit: rad, description: "joint angle used"}
  - {name: shoulder_lift_joint, dtype: Float64, unit: rad, description: "joint angle used"}
  - {name: elbow_joint, dtype: Float64, unit: rad, description: "joint angle used"}
  - {name: wrist_1_joint, dtype: Float64, unit: rad, description: "joint angle used"}
  - {name: wrist_2_joint, dtype: Float64, unit: rad, description: "joint angle used"}
  - {name: wrist_3_joint, dtype: Float64, unit: rad, description: "joint angle used"}

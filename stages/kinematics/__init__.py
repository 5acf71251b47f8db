"""Kinematics: any UR arm or URDF (`arm.load`), the UR5 itself, the Shadow Hand, Rokoko retargeting.

Modules:
- `arm`: Forward kinematics of a serial arm from a URDF: a bundled UR arm or any URDF file.
- `rokoko`: Rokoko Studio live JSON v3 frames <-> the 24 Shadow Hand joint angles (report Table 2
  order).
- `shadow`: Shadow Dexterous Hand fingertip positions from the 24 joint angles (the report's Tables
  4 to 6).
- `ur5`: UR5 forward and inverse kinematics from example-robot-data's URDF, in the base_link frame.
"""

__all__ = [
    "arm", "rokoko", "shadow", "ur5",
]

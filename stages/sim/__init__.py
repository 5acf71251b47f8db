"""The sample simulator: `session.simulate_session` plans, renders and writes one session.

Modules:
- `composite`: Alpha compositing of rendered patches (premultiplied BGRA) over BGR frames.
- `config`: What the simulator needs from params.yaml `sample`; frames and session both use it.
- `effects`: Recording faults and image effects of the lab preset: drops, jitter, gaps, light,
  occluders.
- `face`: Draw a head: the MediaPipe canonical face mesh textured with a public-domain face photo.
- `frames`: Per-stream message generators of a session, each with its truth rows computed up front.
- `glove`: The hand inside the Rokoko glove: the report's five poses as Shadow joint angles
  (degrees).
- `human`: Participants: body layout, head-gaze coupling, reach end points, hand and arm geometry.
- `lab`: The `lab` preset: what makes real recordings hard, as params and as changes to a session
  plan.
- `layout`: The simulated work cell (the thesis's Fig. 4.1): robot, table, cameras, where people
  sit.
- `marker`: Draw the gloved hand with its ArUco marker into the hand camera (supersampled warp).
- `motion`: Minimum-jerk sub-movements (Flash and Hogan 1985) and smooth noise, as functions of
  time.
- `plan`: Session timelines: what the robot, the head, the hand and the glove do, and when.
- `portable`: OpenCV's results the same on every x86-64 CPU while the simulator draws.
- `prefetch`: Run a stream's frame generator in a background thread, so one session uses two
  cores.
- `render`: Camera model and image degradation, and the two renderers usable without a session.
- `robot`: The UR5: tool0 targets, IK, minimum-jerk joint-space moves, joint states at 125 Hz.
- `session`: Simulate one session: plan it, render its frames, write the MCAP and the truth table.
"""

__all__ = [
    "composite", "config", "effects", "face", "frames", "glove", "human", "lab", "layout",
    "marker", "motion", "plan", "portable", "prefetch", "render", "robot", "session",
]

"""The autopilots jsbnav is the world of, each a lockstep frame driver of the run.

- :mod:`.px4_hil`: PX4's simulator link (HIL_SENSOR, HIL_GPS, HIL_ACTUATOR_CONTROLS);
- :mod:`.px4_sitl`: PX4 SITL started and stopped by jsbnav, and the ground station it needs to arm
  (HEARTBEAT, parameters, Takeoff mode), for ``jsbnav px4``;
- :mod:`.ardupilot_json`: ArduPilot's JSON SITL physics backend (servo frames in, state out).
- :mod:`.process`: an autopilot's SITL binary as a child of the run: found, started, watched, always stopped.
- :mod:`.arduplane`: ArduPlane SITL for ``jsbnav ardupilot``: its command line and ports, a mission
  uploaded, AUTO and arming from a ground station on SERIAL0 (an output of the run, like PX4's:
  both work in the flight's time, which is the autopilot's).
- :mod:`.gcs_forward`: ``--gcs``: the autopilot's own MAVLink link forwarded to the user's ground
  stations and back, the true aircraft beside it as a vehicle of its own (an output of the run).
"""

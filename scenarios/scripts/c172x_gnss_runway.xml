<?xml version="1.0"?>
<!--
  jsbnav: c172x_gnss on the runway (JSBSim's reset00: 29.7595260 N geodetic, 95.1638390 W, 1.31 m
  MSL, heading north), engine started, for an outside autopilot to fly: ArduPlane through jsbnav's
  JSON SITL backend (jsbnav ardupilot; aircraft_configs/c172x_gnss/ardupilot.parm). Nothing of
  c172x's own autopilot is engaged: throttle, surfaces and nose wheel are ArduPilot's servo outputs.
  400 Hz, so that ArduPilot's SIM_RATE_HZ = 400 gives one FDM step per servo frame.
-->
<runscript name="jsbnav c172x_gnss runway, for ArduPilot">
  <use aircraft="c172x_gnss" initialize="reset00"/>
  <run start="0.0" end="7200" dt="0.0025">

    <event name="Engine start">
      <condition> simulation/sim-time-sec ge 0.0 </condition>
      <set name="fcs/mixture-cmd-norm" value="1.0"/>
      <set name="propulsion/magneto_cmd" value="3"/>
      <set name="propulsion/starter_cmd" value="1"/>
    </event>

    <event name="Starter off">
      <condition> simulation/sim-time-sec ge 5.0 </condition>
      <set name="propulsion/starter_cmd" value="0"/>
    </event>
  </run>
</runscript>

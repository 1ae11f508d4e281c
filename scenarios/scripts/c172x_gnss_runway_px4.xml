<?xml version="1.0"?>
<!--
  jsbnav: c172x_gnss on the runway for PX4 to fly (jsbnav px4; scenarios/px4_runway.toml):
  JSBSim's reset00 (29.7595260 N geodetic, 95.1638390 W, 1.31 m MSL, heading north), engine
  started, brakes set. PX4 boots disarmed and sends zeros (idle) while its estimator aligns, so the
  brakes hold the aircraft still until PX4's runway takeoff opens the throttle; then they are
  released, as a pilot does. 100 Hz, one HIL_SENSOR per FDM step: the rate jsbnav flies PX4 at
  (README "Flying PX4 SITL" says why; PX4's own simulators send 250 Hz).
-->
<runscript name="jsbnav c172x_gnss runway, for PX4">
  <use aircraft="c172x_gnss" initialize="reset00"/>
  <run start="0.0" end="7200" dt="0.01">

    <event name="Engine start, brakes set">
      <condition> simulation/sim-time-sec ge 0.0 </condition>
      <set name="fcs/mixture-cmd-norm" value="1.0"/>
      <set name="propulsion/magneto_cmd" value="3"/>
      <set name="propulsion/starter_cmd" value="1"/>
      <set name="fcs/left-brake-cmd-norm" value="1.0"/>
      <set name="fcs/right-brake-cmd-norm" value="1.0"/>
    </event>

    <event name="Starter off">
      <condition> simulation/sim-time-sec ge 5.0 </condition>
      <set name="propulsion/starter_cmd" value="0"/>
    </event>

    <event name="Brakes released at takeoff throttle">
      <condition> fcs/throttle-cmd-norm ge 0.3 </condition>
      <set name="fcs/left-brake-cmd-norm" value="0.0"/>
      <set name="fcs/right-brake-cmd-norm" value="0.0"/>
    </event>
  </run>
</runscript>

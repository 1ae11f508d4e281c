<?xml version="1.0"?>
<!--
  jsbnav: the embedded closed loop. c172x_gnss (aircraft_configs/) cruises at 4000 ft on heading
  200 in a steady 15 kt wind from the north-west. c172x's own autopilot holds heading and altitude;
  from t = 5 s the GNSS autothrottle holds the ground speed the receiver measures
  (jsbnav/gnss/ground-speed-mps) at jsbnav/autothrottle/setpoint-mps, which the scenario sets.
-->
<runscript name="jsbnav c172x_gnss ground-speed hold">
  <use aircraft="c172x_gnss" initialize="reset01"/>
  <run start="0.0" end="1500" dt="0.00833333333333333333">

    <event name="Engine start">
      <condition> simulation/sim-time-sec ge 0.0 </condition>
      <set name="fcs/mixture-cmd-norm" value="1.0"/>
      <set name="fcs/throttle-cmd-norm" value="0.75"/>
      <set name="propulsion/magneto_cmd" value="3"/>
      <set name="propulsion/starter_cmd" value="1"/>
    </event>

    <event name="Trim">
      <condition> simulation/sim-time-sec gt 1.0 </condition>
      <set name="simulation/do_simple_trim" value="1"/>
    </event>

    <event name="Hold heading, altitude and the measured ground speed">
      <condition> simulation/sim-time-sec ge 5 </condition>
      <set name="ap/heading_setpoint" value="200"/>
      <set name="ap/heading_hold" value="1"/>
      <set name="ap/altitude_setpoint" value="4000.0"/>
      <set name="ap/altitude_hold" value="1"/>
      <set name="jsbnav/autothrottle/engage" value="1"/>
    </event>

    <event name="Wind">
      <description>15 kt from the north-west, set after the trim so that it is not trimmed out.</description>
      <condition> simulation/sim-time-sec ge 10 </condition>
      <set name="atmosphere/wind-north-fps" value="-17.9" action="FG_RAMP" tc="20"/>
      <set name="atmosphere/wind-east-fps" value="17.9" action="FG_RAMP" tc="20"/>
    </event>
  </run>
</runscript>

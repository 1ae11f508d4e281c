<?xml version="1.0"?>
<!--
  jsbnav: an hour of c172x cruise at 4000 ft on its bundled autopilot, flying a box
  pattern (200, 290, 20, 110 degrees, ten minutes per leg) in a steady 15 kt wind from
  the north-west, so that the true ground speed changes with every leg.
  Scenarios may stop it earlier with flight.duration_s.
-->
<runscript name="jsbnav c172x cruise box">
  <use aircraft="c172x" initialize="reset01"/>
  <run start="0.0" end="3600" dt="0.00833333333333333333">

    <event name="Wind and engine start">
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

    <event name="Hold heading and altitude">
      <condition> simulation/sim-time-sec ge 5 </condition>
      <set name="ap/heading_setpoint" value="200"/>
      <set name="ap/heading_hold" value="1"/>
      <set name="ap/altitude_setpoint" value="4000.0"/>
      <set name="ap/altitude_hold" value="1"/>
    </event>

    <event name="Wind">
      <description>15 kt from the north-west, set after the trim so that it is not trimmed out.</description>
      <condition> simulation/sim-time-sec ge 10 </condition>
      <set name="atmosphere/wind-north-fps" value="-17.9" action="FG_RAMP" tc="20"/>
      <set name="atmosphere/wind-east-fps" value="17.9" action="FG_RAMP" tc="20"/>
    </event>

    <event name="Leg 2">
      <condition> simulation/sim-time-sec ge 600 </condition>
      <set name="ap/heading_setpoint" value="290"/>
    </event>
    <event name="Leg 3">
      <condition> simulation/sim-time-sec ge 1200 </condition>
      <set name="ap/heading_setpoint" value="20"/>
    </event>
    <event name="Leg 4">
      <condition> simulation/sim-time-sec ge 1800 </condition>
      <set name="ap/heading_setpoint" value="110"/>
    </event>
    <event name="Leg 5">
      <condition> simulation/sim-time-sec ge 2400 </condition>
      <set name="ap/heading_setpoint" value="200"/>
    </event>
    <event name="Leg 6">
      <condition> simulation/sim-time-sec ge 3000 </condition>
      <set name="ap/heading_setpoint" value="290"/>
    </event>
  </run>
</runscript>

<?xml version="1.0"?>
<!--
  jsbnav: c172x_gnss (aircraft_configs/) in cruise at 4000 ft, heading 200, in a steady 15 kt wind
  from the north-west, its throttle flown by the GNSS autothrottle from 30 s on: the loop is closed
  on the receiver's measured ground speed (jsbnav/gnss/ground-speed-mps). The commanded speed is
  jsbnav/autothrottle/setpoint-mps (45 m/s unless a scenario's [flight.properties] sets it).
-->
<runscript name="jsbnav c172x_gnss cruise on the GNSS autothrottle">
  <use aircraft="c172x_gnss" initialize="reset01"/>
  <run start="0.0" end="900" dt="0.00833333333333333333">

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

    <event name="Hold heading and altitude">
      <condition> simulation/sim-time-sec ge 5 </condition>
      <set name="ap/heading_setpoint" value="200"/>
      <set name="ap/heading_hold" value="1"/>
      <set name="ap/altitude_setpoint" value="4000.0"/>
      <set name="ap/altitude_hold" value="1"/>
    </event>

    <event name="Wind">
      <condition> simulation/sim-time-sec ge 10 </condition>
      <set name="atmosphere/wind-north-fps" value="-17.9" action="FG_RAMP" tc="20"/>
      <set name="atmosphere/wind-east-fps" value="17.9" action="FG_RAMP" tc="20"/>
    </event>

    <event name="Autothrottle on">
      <condition> simulation/sim-time-sec ge 30 </condition>
      <set name="jsbnav/autothrottle/engage" value="1"/>
    </event>
  </run>
</runscript>

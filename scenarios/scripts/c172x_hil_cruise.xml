<?xml version="1.0"?>
<!--
  jsbnav: a c172x_gnss cruise at 4000 ft for an external HIL autopilot (jsbnav run with the hil option or
  a [hil] table). The script only starts the engine and trims; from then on the autopilot flies,
  through HIL_ACTUATOR_CONTROLS mapped by aircraft_configs/c172x_gnss/controls.toml.
-->
<runscript name="jsbnav c172x_gnss HIL cruise">
  <use aircraft="c172x_gnss" initialize="reset01"/>
  <run start="0.0" end="3600" dt="0.00833333333333333333">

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
  </run>
</runscript>

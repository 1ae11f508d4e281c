<?xml version="1.0"?>
<!--
  jsbnav: nose-wheel steering an outside controller can drive (ArduPilot's GroundSteering output,
  SERVO5 in ardupilot.parm; controls.toml maps it).

  c172x's nose gear (max_steer 10 deg) takes fcs/steer-pos-deg[0], which JSBSim sets from
  fcs/steer-cmd-norm; but c172x's Autopilot system writes fcs/steer-cmd-norm every step (0 unless
  its roll autopilot steers on the ground), so a value set from outside never reaches the wheel.
  This channel runs after it and sets the wheel from the sum of the two commands, clipped:
  with jsbnav/steer-cmd-norm at its default 0 the aircraft steers exactly as c172x does.

  Input:  jsbnav/steer-cmd-norm, -1..1, +1 steers right (nose wheel 10 deg to the right)
  Output: fcs/steer-pos-deg[0]
-->
<system name="jsbnav nose-wheel steering">
  <property value="0.0">jsbnav/steer-cmd-norm</property>

  <channel name="Nose-wheel steering">
    <summer name="jsbnav/steering/cmd-norm">
      <input>jsbnav/steer-cmd-norm</input>
      <input>fcs/steer-cmd-norm</input>
      <clipto>
        <min>-1</min>
        <max>1</max>
      </clipto>
    </summer>
    <pure_gain name="jsbnav/steering/pos-deg">
      <input>jsbnav/steering/cmd-norm</input>
      <gain>10.0</gain>
      <output>fcs/steer-pos-deg[0]</output>
    </pure_gain>
  </channel>
</system>

<?xml version="1.0"?>
<!--
  jsbnav: an autothrottle that holds a commanded ground speed as the SNS receiver measures it.

  Input:  jsbnav/gnss/ground-speed-mps, the receiver's W_m(k) = W(k) + eps(k), written by jsbnav
          into the property tree every receiver sample (held between samples, as a real receiver
          output is). The true ground speed, velocities/vg-fps, is not used: this is what makes the
          loop closed on the corrupted navigation.
  Output: fcs/throttle-cmd-norm while jsbnav/autothrottle/engage is 1; left alone otherwise.

  Interface (set them from a script's events):
    jsbnav/autothrottle/engage         0 or 1
    jsbnav/autothrottle/setpoint-mps   the commanded ground speed, m/s
    jsbnav/autothrottle/bias           the throttle the PI acts around (about the cruise setting)
    jsbnav/autothrottle/kp             throttle per m/s of error
    jsbnav/autothrottle/ki             throttle per m/s of error per second
  Tuned on c172x at 4000 ft near 54 m/s (about 100 kt true airspeed): a step of the measured speed
  settles in about a minute. The loop keeps a slow oscillation of about 0.6 m/s rms with a period
  near 100 s: the speed couples with c172x's own altitude hold (elevator), which was tuned at a fixed
  throttle. Averaged over a few minutes the true speed sits within 0.1 m/s of what it should.
-->
<system name="jsbnav GNSS autothrottle">
  <property value="0">jsbnav/autothrottle/engage</property>
  <property value="54.0">jsbnav/autothrottle/setpoint-mps</property>
  <property value="0.72">jsbnav/autothrottle/bias</property>
  <property value="0.1">jsbnav/autothrottle/kp</property>
  <property value="0.005">jsbnav/autothrottle/ki</property>
  <property value="0.0">jsbnav/gnss/ground-speed-mps</property>

  <channel name="GNSS autothrottle">
    <summer name="jsbnav/autothrottle/error-mps">
      <input>jsbnav/autothrottle/setpoint-mps</input>
      <input>-jsbnav/gnss/ground-speed-mps</input>
    </summer>

    <!-- The integrator: reset (-1) while disengaged, held (1) while the throttle is against a
         stop and the error pushes it further (anti-windup), running (0) otherwise. -->
    <switch name="jsbnav/autothrottle/integrator-mode">
      <default value="0"/>
      <test value="-1">
        jsbnav/autothrottle/engage lt 0.5
      </test>
      <test logic="OR" value="1">
        <test logic="AND">
          fcs/throttle-cmd-norm ge 0.999
          jsbnav/autothrottle/error-mps gt 0
        </test>
        <test logic="AND">
          fcs/throttle-cmd-norm le 0.051
          jsbnav/autothrottle/error-mps lt 0
        </test>
      </test>
    </switch>

    <pid name="jsbnav/autothrottle/pi">
      <input>jsbnav/autothrottle/error-mps</input>
      <kp>jsbnav/autothrottle/kp</kp>
      <ki>jsbnav/autothrottle/ki</ki>
      <kd>0.0</kd>
      <trigger>jsbnav/autothrottle/integrator-mode</trigger>
    </pid>

    <summer name="jsbnav/autothrottle/throttle-cmd-norm">
      <input>jsbnav/autothrottle/bias</input>
      <input>jsbnav/autothrottle/pi</input>
      <clipto>
        <min>0.05</min>
        <max>1.0</max>
      </clipto>
    </summer>

    <switch name="jsbnav/autothrottle/output">
      <default value="fcs/throttle-cmd-norm"/>
      <test value="jsbnav/autothrottle/throttle-cmd-norm">
        jsbnav/autothrottle/engage ge 0.5
      </test>
      <output>fcs/throttle-cmd-norm</output>
    </switch>
  </channel>
</system>

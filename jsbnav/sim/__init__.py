"""Everything that talks to JSBSim: the flight and its true state, the aircraft, the sensors, the controls.

- :mod:`.flight`: scripts, aircraft lookup and variants, the flight stepped and sampled at the
  receiver rate, the receiver's fix published into the property tree;
- :mod:`.sensors`: IMU, magnetometer and air data from the flight's state, with seeded noise;
- :mod:`.controls`: mapping files from a controller's outputs onto JSBSim's control properties.
"""

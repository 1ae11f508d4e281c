"""jsbnav: fault-aware satellite-navigation (SNS/GNSS) errors for JSBSim flights.

Conventions, for the whole package:
- SI units inside, with the unit in every physical name (``ground_speed_mps``, ``tau_s``);
  conversions happen only at the borders (:mod:`jsbnav.units`): right after reading JSBSim and
  right before encoding MAVLink.
- Velocities in the local NED frame; positions as WGS-84 geodetic degrees and metres.
- Time in seconds since the start of the simulation; receiver sample k is at k / rate_hz.

Data flows scenario -> flight (truth, :mod:`jsbnav.flight`) -> model (error, :mod:`jsbnav.model`)
-> outputs (:mod:`jsbnav.records`, :mod:`jsbnav.plot`); :mod:`jsbnav.runner` wires them and
:mod:`jsbnav.cli` is a thin command line over it.
"""

__version__ = "0.1.0"

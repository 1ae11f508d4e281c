"""The one compiled piece, optional: the JSON lockstep's ordinary frames (jsbnav/autopilots/_lockstep.c).

Everything else is in pyproject.toml. Where no C compiler is at hand the build goes on without it
(``optional``) and the lockstep takes its Python path, the same to the bit and slower
(README, "ArduPilot"). ``-ffp-contract=off``: no fused multiply-adds, so that the compiled
arithmetic rounds as Python's does.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("jsbnav.autopilots._lockstep", ["jsbnav/autopilots/_lockstep.c"], optional=True,
                             extra_compile_args=["-O2", "-ffp-contract=off"])])

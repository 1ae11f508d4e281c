"""The one compiled piece, optional: the JSON lockstep's ordinary frames (jsbnav/autopilots/_lockstep.c).

Everything else is in pyproject.toml. Where no C compiler is at hand the build goes on without it
(``optional``: the install succeeds) and the lockstep flies every frame through its Python path,
the same to the bit at about half the speed, saying so once per flight
(jsbnav/autopilots/ardupilot_json.py, its module docstring). ``-ffp-contract=off``: no fused multiply-adds, so that the compiled
arithmetic rounds as Python's does.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("jsbnav.autopilots._lockstep", ["jsbnav/autopilots/_lockstep.c"], optional=True,
                             extra_compile_args=["-O2", "-ffp-contract=off"])])

"""Flights with a real autopilot's SITL binary: start it, be its ground station, fly, stop it.

``jsbnav px4`` (:func:`fly_px4`): PX4 SITL on jsbnav's HIL link, in lockstep, with jsbnav as its
ground station (:mod:`jsbnav.autopilots.px4_sitl`). The autopilots' modules know their binaries,
ports and protocols; this one puts them together with a run (:func:`jsbnav.runner.run_scenario`),
which is why it sits beside the runner rather than in :mod:`jsbnav.autopilots`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from .autopilots.px4_sitl import (
    DEFAULT_AIRFRAME,
    PX4_PARAMS_FILE,
    Px4Config,
    Px4GroundStation,
    Px4Sitl,
    free_instance,
    load_px4_params,
    px4_ports,
)
from .errors import JsbnavError
from .runner import RunResult, default_run_dir, run_scenario
from .scenario import Scenario
from .sim.flight import PROJECT_AIRCRAFT_DIR, script_aircraft

__all__ = ["fly_px4"]


def fly_px4(scenario: Scenario, run_dir: Path | None, *, binary: str | Path | None = None, romfs: Path | None = None,
            instance: int | None = None, params: Path | None = None, takeoff: bool = True, plot: bool | None = None,
            progress: TextIO | None = None, warn: Callable[[str], None] = lambda line: None) -> RunResult:
    """``jsbnav px4``: fly ``scenario`` (it needs a lockstep [hil]) with PX4 SITL as its autopilot.

    With ``binary`` (or $JSBNAV_PX4) jsbnav starts PX4 as instance ``instance`` (default: the first
    with free ports) and stops it however the run ends; without, it waits for a PX4 started by
    hand as instance ``instance`` (default 0). The ground station follows the scenario's [px4]
    (:class:`~jsbnav.autopilots.px4_sitl.Px4Config`); ``params``, the PX4 parameter file, overrides
    its ``params`` (default the aircraft's ``px4.params``); ``takeoff = False`` only sets them.
    Returns the run as :func:`run_scenario` does.
    """
    if scenario.hil is None:
        raise JsbnavError(f"{scenario.path}: no [hil] table: PX4 SITL needs jsbnav as its simulator")
    if not scenario.hil.lockstep:
        raise JsbnavError(f"{scenario.path}: hil.lockstep = false: PX4 SITL runs in lockstep with its simulator")
    found = Px4Sitl.find(binary)
    if instance is None:
        instance = free_instance() if found is not None else 0
    ports = px4_ports(instance)
    scenario = scenario.with_hil(f"tcpin:127.0.0.1:{ports['simulator_tcp']}")
    base = scenario.px4 or Px4Config()
    if params is None and base.params_file is not None:
        params = Path(base.params_file)
    if params is None:
        shipped = PROJECT_AIRCRAFT_DIR / script_aircraft(scenario.flight.script) / PX4_PARAMS_FILE
        params = shipped if shipped.is_file() else None
    values = load_px4_params(params) if params is not None else ()
    config = dataclasses.replace(base, gcs_url=f"udpout:127.0.0.1:{ports['gcs_udp']}", params=values,
                                 params_file=str(params) if params is not None else None, takeoff=takeoff and base.takeoff)
    run_dir = Path(run_dir if run_dir is not None else default_run_dir(scenario)).resolve()
    px4 = Px4Sitl(found, run_dir, instance=instance, romfs=romfs) if found is not None else None
    try:
        if px4 is None:
            warn(f"start PX4 SITL now as instance {instance}: PX4_SYS_AUTOSTART={DEFAULT_AIRFRAME} px4 -d -i {instance} ROMFS "
                 f"(it connects to TCP {ports['simulator_tcp']}; jsbnav is its ground station on UDP {ports['gcs_udp']})")
        else:
            warn(f"started PX4 SITL {found} as instance {instance} (pid {px4.process.pid}); its output goes to {px4.log_path}")
        check = px4.check if px4 is not None else (lambda: None)
        companions = [lambda streamer: Px4GroundStation(config, streamer, warn, check)]
        if px4 is not None:
            companions.append(lambda streamer: px4)
        return run_scenario(scenario, run_dir, plot=plot, progress=progress, warn=warn,
                            autopilot_check=check if px4 is not None else None, companions=companions)
    finally:
        if px4 is not None:
            px4.stop()

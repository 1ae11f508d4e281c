"""Flights with a real autopilot's SITL binary: start it, be its ground station, fly, stop it.

- ``jsbnav ardupilot`` (:func:`fly_ardupilot`): ArduPlane SITL on jsbnav's JSON physics backend,
  in lockstep, its GPS jsbnav's GPS_INPUT, a mission uploaded and flown
  (:mod:`jsbnav.autopilots.ardupilot_json`, :mod:`jsbnav.autopilots.arduplane`);
- ``jsbnav px4`` (:func:`fly_px4`): PX4 SITL on jsbnav's HIL link, in lockstep, with jsbnav as its
  ground station (:mod:`jsbnav.autopilots.px4_sitl`).

Both take the binary as an argument (the command line's option, or its environment variable as
:mod:`jsbnav.cli` reads it), and without one wait for an autopilot started by hand. With ``gcs``
(``--gcs URL``), the autopilot jsbnav starts is watched from the user's ground stations, the true
aircraft beside it (:mod:`jsbnav.autopilots.gcs_forward`). An instance jsbnav starts is claimed for the run
(:func:`jsbnav.autopilots.process.claim_instance`), so flights side by side (a campaign's workers)
never share ports. The autopilots' modules know their binaries, ports and protocols; this one puts
them together with a run (:func:`jsbnav.runner.run_scenario`), which is why it sits beside the
runner rather than in :mod:`jsbnav.autopilots`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from .autopilots import arduplane, gps_port
from .autopilots.ardupilot_json import ArduPilotJSON, JsonBackendConfig
from .autopilots.gcs_forward import GcsForwarder
from .autopilots.process import InstanceClaim
from .autopilots.px4_sitl import (
    DEFAULT_AIRFRAME,
    PX4_PARAMS_FILE,
    Px4Config,
    Px4GroundStation,
    Px4Sitl,
    claim_instance,
    load_px4_params,
    px4_ports,
)
from .errors import JsbnavError, UsageError
from .gnss_protocols.link import PtyLink
from .mavlink.link import LinkError, check_url
from .run_timing import RunTiming
from .runner import RunResult, default_run_dir, run_scenario
from .scenario import Scenario
from .sim.aircraft import PROJECT_AIRCRAFT_DIR, find_aircraft
from .sim.script import read_script, script_aircraft

__all__ = ["fly_ardupilot", "fly_px4", "ARDUPILOT_TIMEOUT_S", "ARDUPILOT_CONNECT_TIMEOUT_S"]

ARDUPILOT_TIMEOUT_S = 10.0  # an ArduPlane jsbnav started: silence after its first frame ends the run
ARDUPILOT_CONNECT_TIMEOUT_S = 60.0  # and its first frame must come within this


def fly_ardupilot(scenario: Scenario, run_dir: Path | None, *, binary: str | Path | None = None, defaults: str | None = None,
                  mission: Path | None = None, speedup: float | None = None, listen: tuple[str, int] = ("127.0.0.1", 9002),
                  mavlink: list[str] | None = None, rates: list[tuple[str, float]] | tuple = (), timeout_s: float | None = None,
                  connect_timeout_s: float | None = None, controls: Path | None = None, lockstep: str | None = None,
                  plot: bool | None = None, gcs: Sequence[str] = (), gps: str | None = None,
                  listen_address: str = arduplane.LOOPBACK,
                  progress: TextIO | None = None, warn: Callable[[str], None] = lambda line: None,
                  timing: RunTiming | None = None) -> RunResult:
    """``jsbnav ardupilot``: fly ``scenario`` with ArduPlane SITL through jsbnav's JSON backend.

    With ``binary`` jsbnav starts ArduPlane on a claimed instance, with ``defaults``
    (comma-separated ArduPilot defaults files) before the aircraft's
    ``ardupilot.parm``, uploads ``mission`` (default: the scenario's ``[ardupilot] mission``), arms
    in AUTO and stops it however the run ends; silence then ends the run after ``timeout_s``
    (default 10 s) and the first frame must come within ``connect_timeout_s`` (default 60 s).
    Without a binary it waits on ``listen`` for an ArduPilot started by hand (flown from its own
    ground station: the scenario's mission is not used), with no time-outs unless given.
    ``mavlink`` replaces the scenario's outputs (ArduPilot's port for GPS_INPUT), ``rates`` its
    message rates. ``gcs``: ground stations (connection strings, e.g. ``udpout:127.0.0.1:14550``)
    forwarded to and from ArduPlane's SERIAL2, with the true aircraft beside it
    (:mod:`jsbnav.autopilots.gcs_forward`); they need the ArduPlane jsbnav starts. Returns the run as
    :func:`run_scenario` does. ``gps`` (``--gps ubx|nmea``): ArduPlane's own GPS driver on SERIAL3
    gets the receiver's bytes in that protocol instead of GPS_INPUT (:mod:`jsbnav.autopilots.gps_port`);
    it needs the ArduPlane jsbnav starts. ``listen_address`` (``--listen-address``): 127.0.0.1, the
    ArduPlane jsbnav starts connects its serial ports to jsbnav on loopback and listens on none; 0.0.0.0,
    SITL's own TCP servers on every interface (:func:`jsbnav.autopilots.arduplane.serial_args`).
    """
    _check_gcs(gcs)
    if gps is not None:
        gps_port.check_protocol(gps)
    aircraft = read_script(scenario.flight.script).aircraft
    parm = find_aircraft(aircraft, scenario.flight.script) / aircraft / "ardupilot.parm"
    given_mission = mission is not None
    mission = mission if given_mission else scenario.ardupilot.mission
    launch = arduplane.ArduPlaneConfig.resolve(binary, defaults, parm if parm.is_file() else None,
                                               mission if given_mission else None, speedup)
    if gcs and launch is None:
        raise JsbnavError("--gcs needs the ArduPlane jsbnav starts (--arduplane PATH or $JSBNAV_ARDUPLANE); connect a ground "
                          "station to an ArduPlane started by hand directly, e.g. to its SERIAL2 (tcp:127.0.0.1:5763)")
    if gps is not None and launch is None:
        raise UsageError("--gps needs the ArduPlane jsbnav starts (--arduplane PATH or $JSBNAV_ARDUPLANE); for one started "
                         f"by hand, give it --serial3 tcp:5764 and GPS1_TYPE {gps_port.ARDUPILOT_GPS_TYPE[gps]}, SIM_GPS1_ENABLE 0")
    arduplane.serial_args(0, listen_address)  # checked before anything starts
    if launch is None and listen_address != arduplane.LOOPBACK:
        raise UsageError("--listen-address is where the ArduPlane jsbnav starts has its serial ports (--arduplane PATH or "
                         f"${arduplane.ARDUPLANE_ENV}); one started by hand listens where its own command line says")
    if launch is not None:
        launch = dataclasses.replace(launch, listen_address=listen_address, gcs=bool(gcs))
    connect_out = launch is not None and listen_address == arduplane.LOOPBACK  # ArduPlane connects to jsbnav's listeners
    scheme = "tcpin" if connect_out else "tcp"
    if gps is not None:
        launch = dataclasses.replace(launch, gps=gps)
        rates = [*rates, ("GPS_INPUT", 0.0)]  # its GPS is the driver's: SERIAL1 carries its telemetry only
    if launch is not None and not given_mission and mission is not None:
        launch = dataclasses.replace(launch, mission=tuple(arduplane.read_waypoints(mission)))
    # Absolute: JSBSim resolves an aircraft variant's folder (in the run folder) against its own root.
    run_dir = Path(run_dir if run_dir is not None else default_run_dir(scenario)).absolute()
    claim: InstanceClaim | None = None
    launcher = None
    host, port = listen
    if launch is not None:  # jsbnav starts ArduPlane: its ports follow the instance it claims
        claim = arduplane.claim_instance(first=os.getpid() % arduplane.INSTANCES)
        sitl = arduplane.ports(claim.number)
        host, port = "127.0.0.1", sitl.servo_udp
        own = f"{scheme}:127.0.0.1:{sitl.serial1_tcp}"  # SERIAL1
        # SERIAL1 connecting to jsbnav must find it listening: the --mavlink URLs go beside it
        mavlink = [own, *(url for url in mavlink or () if url != own)] if connect_out else mavlink or [own]
        launcher = arduplane.ArduPlaneLauncher(launch, run_dir, claim.number, warn)
        timeout_s = ARDUPILOT_TIMEOUT_S if timeout_s is None else timeout_s
        connect_timeout_s = ARDUPILOT_CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s
    try:
        scenario = scenario.with_mavlink(mavlink, "ardupilot", list(rates))
        if not scenario.mavlink.outputs:
            raise JsbnavError(f"{scenario.path}: no MAVLink output for GPS_INPUT: give ArduPilot's MAVLink port with --mavlink, "
                              "e.g. --mavlink tcp:127.0.0.1:5762")
        hand_start = () if launch is not None else (
            *(arduplane.defaults_files(defaults) if defaults else ()), *((parm,) if parm.is_file() else ()))
        config = JsonBackendConfig(host=host, port=port, timeout_s=timeout_s, connect_timeout_s=connect_timeout_s,
                                   controls=controls, lockstep=lockstep or scenario.ardupilot.lockstep,
                                   hand_start_defaults=hand_start)
        with ArduPilotJSON(config, warn, launcher) as backend:
            try:
                station = launcher.station if launcher is not None else None
                companions = [lambda streamer: station] if station is not None else []
                if gps is not None:  # SERIAL3: GPS1, its own driver, opened at the first sample
                    companions.append(lambda streamer: gps_port.GpsPort(scenario, gps, f"{scheme}:127.0.0.1:{sitl.serial3_tcp}", warn))
                if gcs:  # SERIAL2: a link of its own, opened at the first sample (ArduPlane is up by then), or now if it listens
                    companions.append(lambda streamer: GcsForwarder(f"{scheme}:127.0.0.1:{sitl.serial2_tcp}", gcs, warn,
                                                                    open_now=connect_out))
                return run_scenario(scenario, run_dir, plot=plot, progress=progress, warn=warn, driver=backend,
                                    companions=companions, timing=timing)
            finally:
                if launcher is not None:
                    launcher.stop()
    finally:
        if claim is not None:
            claim.release()


def fly_px4(scenario: Scenario, run_dir: Path | None, *, binary: str | Path | None = None, romfs: Path | None = None,
            instance: int | None = None, params: Path | None = None, takeoff: bool = True, plot: bool | None = None,
            gcs: Sequence[str] = (), gps: str | None = None, progress: TextIO | None = None,
            warn: Callable[[str], None] = lambda line: None, timing: RunTiming | None = None) -> RunResult:
    """``jsbnav px4``: fly ``scenario`` (it needs a lockstep [hil]) with PX4 SITL as its autopilot.

    With ``binary`` jsbnav starts PX4 as instance ``instance`` (default: the first
    with free ports) and stops it however the run ends; without, it waits for a PX4 started by
    hand as instance ``instance`` (default 0). The ground station follows the scenario's [px4]
    (:class:`~jsbnav.autopilots.px4_sitl.Px4Config`); ``params``, the PX4 parameter file, overrides
    its ``params`` (default the aircraft's ``px4.params``); ``takeoff = False`` only sets them.
    ``gcs``: ground stations (connection strings, e.g. ``udpout:127.0.0.1:14550``) forwarded to and
    from a second MAVLink link of PX4's, which jsbnav starts for them, with the true aircraft beside
    it (:mod:`jsbnav.autopilots.gcs_forward`); they need the PX4 jsbnav starts. ``gps``
    (``--gps ubx|nmea``): PX4's own gps driver, started on a pseudo-terminal jsbnav makes, gets the
    receiver's bytes in that protocol instead of HIL_GPS (:mod:`jsbnav.autopilots.gps_port`); it
    needs the PX4 jsbnav starts. Returns the run as :func:`run_scenario` does.
    """
    if scenario.hil is None:
        raise JsbnavError(f"{scenario.path}: no [hil] table: PX4 SITL needs jsbnav as its simulator")
    if not scenario.hil.lockstep:
        raise JsbnavError(f"{scenario.path}: hil.lockstep = false: PX4 SITL runs in lockstep with its simulator")
    _check_gcs(gcs)
    found = Px4Sitl.find(binary)
    if gcs and found is None:
        raise JsbnavError("--gcs needs the PX4 jsbnav starts (--px4 PATH or $JSBNAV_PX4); in a PX4 started by hand, start "
                          "a MAVLink link of its own for your ground station (in its shell: "
                          "mavlink start -u 18600 -o 14550 -t 127.0.0.1)")
    if gps is not None:
        gps_port.check_protocol(gps)
        if found is None:
            raise UsageError("--gps needs the PX4 jsbnav starts (--px4 PATH or $JSBNAV_PX4); in a PX4 started by hand, start "
                             f"its driver on your receiver's device: {gps_port.px4_gps_start(gps, '/dev/ttyUSB0')}")
    claim = claim_instance() if found is not None and instance is None else None
    try:
        return _fly_px4(scenario, run_dir, found, claim.number if claim is not None else instance or 0, romfs, params,
                        takeoff, plot, tuple(gcs), progress, warn, gps, timing)
    finally:
        if claim is not None:
            claim.release()


def _check_gcs(urls: Sequence[str]) -> None:
    """Each --gcs URL one that a link can be opened with, before any autopilot starts."""
    for url in urls:
        try:
            check_url(url)
        except LinkError as exc:
            raise JsbnavError(f"--gcs: {exc}") from None


def _fly_px4(scenario, run_dir, found, instance, romfs, params, takeoff, plot, gcs, progress, warn, gps=None,
             timing=None) -> RunResult:
    ports = px4_ports(instance)
    scenario = scenario.with_hil(f"tcpin:127.0.0.1:{ports['simulator_tcp']}")
    if gps is not None:  # its gps driver on the pty, HIL_GPS off
        scenario = dataclasses.replace(scenario, hil=dataclasses.replace(scenario.hil, gps=False))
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
    # The forwarder's end of PX4's link for the ground stations, there before PX4 starts: a pseudo-terminal
    # (px4_sitl.GCS_FORWARD_PTY_RC; on UDP, PX4's end would listen on every interface)
    forwarder = None
    if gcs:
        (run_dir / "px4").mkdir(parents=True, exist_ok=True)
        forwarder = GcsForwarder(f"pty:{run_dir / 'px4' / 'gcs-forward'}", gcs, warn, open_now=True)
    # Its receiver: a pseudo-terminal named in the run folder, there before PX4 starts its driver on it
    receiver = None
    if gps is not None:
        (run_dir / "px4").mkdir(parents=True, exist_ok=True)
        receiver = gps_port.GpsPort(scenario, gps, f"pty:{run_dir / 'px4' / 'gps1'}", warn)
    # The PX4 jsbnav starts has its ground-station link on a pseudo-terminal (px4_sitl.GCS_PTY_RC), there before
    # PX4 starts: on UDP it would listen on every interface and take MAVLink from anyone
    gcs_pty = None
    if found is not None and config.gcs_link_only:
        (run_dir / "px4").mkdir(parents=True, exist_ok=True)
        config = dataclasses.replace(config, gcs_url=f"pty:{run_dir / 'px4' / 'gcs'}")
        gcs_pty = PtyLink(config.gcs_url, lambda url, message: warn(f"{url}: {message}"))
    try:
        px4 = (Px4Sitl(found, run_dir, instance=instance, romfs=romfs, ulog=config.ulog, gcs_link_only=config.gcs_link_only,
                       gcs_forward=forwarder is not None,
                       extra_rc=(f"\n# jsbnav --gps {gps}: PX4's gps driver on jsbnav's receiver (a pseudo-terminal)\n"
                                 f"{gps_port.px4_gps_start(gps, receiver.device)}\n") if receiver is not None else "",
                       gcs_device=gcs_pty.device if gcs_pty is not None else None,
                       gcs_forward_device=forwarder.autopilot_device if forwarder is not None else None)
               if found is not None else None)
    except BaseException:
        for made in (forwarder, receiver, gcs_pty):
            if made is not None:
                made.close()
        raise
    try:
        if px4 is None:
            warn(f"start PX4 SITL now as instance {instance}, in an empty folder (it writes its parameters and logs there), "
                 f"ROMFS its build's etc/: PX4_SYS_AUTOSTART={DEFAULT_AIRFRAME} px4 -d -i {instance} ROMFS "
                 f"(it connects to TCP {ports['simulator_tcp']}; jsbnav is its ground station on UDP {ports['gcs_udp']})")
        else:
            left_out = [what for what, out in (("its ULog logger (px4.ulog)", not config.ulog),
                                               ("its onboard, payload and gimbal MAVLink links (px4.gcs_link_only)", config.gcs_link_only)) if out]
            warn(f"started PX4 SITL {found} as instance {instance} (pid {px4.process.pid}); its output goes to {px4.log_path}"
                 + (f"; without {' and '.join(left_out)}" if left_out else "")
                 + (f"; its ground-station link on the pseudo-terminal {gcs_pty.device}" if gcs_pty is not None else "")
                 + (f"; the ground stations' MAVLink link on the pseudo-terminal {forwarder.autopilot_device}"
                    if forwarder is not None else ""))
        check = px4.check if px4 is not None else (lambda: None)
        companions = [lambda streamer: Px4GroundStation(config, streamer, warn, check, link=gcs_pty)]
        if px4 is not None:
            companions.append(lambda streamer: px4)
        if forwarder is not None:
            companions.append(lambda streamer: forwarder)
        if receiver is not None:
            companions.append(lambda streamer: receiver)
        return run_scenario(scenario, run_dir, plot=plot, progress=progress, warn=warn,
                            autopilot_check=check if px4 is not None else None, companions=companions, timing=timing)
    finally:
        if px4 is not None:
            px4.stop()
        if gcs_pty is not None:
            gcs_pty.close()  # the ground station's, closed with it; here too if the run ended before it was made
        if forwarder is not None:
            forwarder.close()  # the run closes its outputs; not made into one when the run failed before them
        if receiver is not None:
            receiver.close()  # likewise (closing twice is safe)

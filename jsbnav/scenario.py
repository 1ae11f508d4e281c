"""Scenario files: TOML, validated whole at load time into frozen configs.

Every key is documented in README.md ("Scenario reference"). An unknown key, a wrong type or an
out-of-range value is a :class:`~jsbnav.errors.ScenarioError` naming the file, the key, the bound
and the value, e.g. ``cruise.toml: sns.ground_speed.tau_s must be > 0, got -1.0``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .autopilots.ardupilot_json import LOCKSTEP_MODES
from .autopilots.px4_hil import HilConfig, steps_per_frame
from .autopilots.px4_sitl import Px4Config
from .errors import ConfigError, FlightError, ScenarioError, UsageError
from .fault_keys import check_windows, receiver_faults
from .gnss_protocols.config import GpsOutputConfig, check_outputs, load_outputs, parse_gps_spec
from .mavlink.stream import MESSAGES, MavlinkConfig
from .samples import ReceiverQuality
from .scenario_jamming import jamming_config
from .sim.aircraft import data_dir, find_aircraft
from .sim.script import ScriptInfo, read_script, resolve_script
from .sim.sensors import SensorNoise, field_from_angles
from .sns import markov
from .sns.channels import CHANNELS, GROUND_SPEED, REFERENCE_SPEED, Channel
from .sns.model import FIXED_VARIANCE, NO_FAILURES, MarkovChainParams, ScheduledFailure, ScheduledVariance, SNSErrorParams
from .sns.receiver import OutageChain, ReceiverConfig, ReceiverEvent
from .sns.stage import SECOND_RECEIVER, Receivers, SecondReceiver  # [receiver2]: its table here, its random streams there
from .tomltable import Table, load_toml

__all__ = ["Scenario", "SecondReceiver", "SECOND_RECEIVER", "FlightConfig", "OutputConfig", "load_scenario", "find_scenario",
           "override", "DEFAULT_RECEIVER_RATE_HZ", "BUNDLED_SCENARIOS_DIR"]

DEFAULT_RECEIVER_RATE_HZ = 10.0
MAX_DESCRIPTION = 10_000  # characters

BUNDLED_SCENARIOS_DIR = data_dir("scenarios")
"""The scenarios that ship with jsbnav (``jsbnav list`` shows them)."""


def find_scenario(given: str | Path, base_dir: Path | None = None) -> Path:
    """The scenario file a user names, by the one rule of every place that takes one (each
    command's SCENARIO, ``jsbnav monitor --scenario``, a suite's ``scenario =``): a file at that
    path, relative to ``base_dir`` (default: the current folder), when there is one; else, for a
    bare name, the bundled scenario of that name (``cruise_mean_jump`` or ``cruise_mean_jump.toml``,
    as ``jsbnav list`` shows them); else the path, for the loader to say it is not found."""
    text = str(given)
    path = Path(text)
    there = path if base_dir is None or path.is_absolute() else base_dir / path
    try:
        if there.exists() or path.name != text:  # a file of that name here wins; a path is a path
            return there
        for name in (text, f"{text}.toml"):
            if (BUNDLED_SCENARIOS_DIR / name).is_file():
                return BUNDLED_SCENARIOS_DIR / name
    except (OSError, ValueError):  # a name the file system cannot hold
        pass
    return there


@dataclass(frozen=True)
class FlightConfig:
    script: Path  # resolved
    script_as_written: str
    receiver_rate_hz: float
    duration_s: float | None
    jsbsim_output: bool = False
    properties: tuple[tuple[str, float], ...] = ()  # JSBSim properties set after the initial conditions
    requested_rate_hz: float | None = None  # the file's receiver_rate_hz (None: the default); receiver_rate_hz is as flown


@dataclass(frozen=True)
class OutputConfig:
    dir: str | None  # None: runs/<name>-seed<seed>
    plot: bool


@dataclass(frozen=True)
class ArduPilotConfig:
    """``[ardupilot]``: what ``jsbnav ardupilot`` does with the ArduPlane it starts."""

    mission: Path | None = None  # a QGC WPL 110 file, resolved against the scenario's folder
    lockstep: str = "pipelined"  # how the JSON backend answers a frame (ardupilot_json.LOCKSTEP_MODES)


@dataclass(frozen=True)
class Scenario:
    path: Path
    name: str
    description: str
    seed: int
    flight: FlightConfig
    sns: dict[str, SNSErrorParams]  # channel name -> its error model; ground_speed always, first
    output: OutputConfig
    receiver: ReceiverConfig = ReceiverConfig()
    mavlink: MavlinkConfig = MavlinkConfig()
    hil: HilConfig | None = None  # None: no external controller (the [hil] table or --hil turn it on)
    second_receiver: SecondReceiver | None = None
    px4: Px4Config | None = None  # [px4]: what jsbnav px4's ground station does (None: its defaults)
    ardupilot: ArduPilotConfig = ArduPilotConfig()
    gps_outputs: tuple[GpsOutputConfig, ...] = ()  # [[gps_output]]: receivers in their own protocols (jsbnav.gnss_protocols)

    @property
    def ground_speed(self) -> SNSErrorParams:
        return self.sns[GROUND_SPEED.name]

    @property
    def receivers(self) -> Receivers:
        """What the run's receivers take of the scenario (:class:`jsbnav.sns.stage.ReceiverStage`)."""
        return Receivers(self.seed, self.sns, self.receiver, self.second_receiver)

    def with_seed(self, seed: int) -> "Scenario":
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise UsageError(f"--seed must be a non-negative integer, got {seed!r}")
        return dataclasses.replace(self, seed=seed)

    def with_mavlink(self, outputs: list[str] | None = None, profile: str | None = None,
                     rates: list[tuple[str, float]] | None = None) -> "Scenario":
        """The command line's --mavlink (replacing the scenario's outputs), --profile and --rate
        (added to the scenario's rate overrides, the command line's winning); a bad one is a
        :class:`~jsbnav.errors.UsageError` that names its option."""
        changes: dict[str, Any] = {}
        if outputs:
            changes["outputs"] = tuple(outputs)
        if profile is not None:
            changes["profile"] = profile
        if rates:
            merged = dict(self.mavlink.rates_hz)
            merged.update(rates)
            changes["rates_hz"] = tuple(merged.items())
        try:
            mavlink = dataclasses.replace(self.mavlink, **changes)
            mavlink.rates(self.flight.receiver_rate_hz)
        except ConfigError as exc:
            option = {"outputs": "--mavlink", "profile": "--profile"}.get(exc.field.partition(".")[0], "--rate")
            raise UsageError(f"{option}: mavlink.{exc.field} {exc.detail}") from None
        return dataclasses.replace(self, mavlink=mavlink)

    def with_gps(self, specs: list[str]) -> "Scenario":
        """The command line's --gps PROTOCOL[@HZ]:LINK (replacing the scenario's [[gps_output]])."""
        try:
            outputs = tuple(parse_gps_spec(spec) for spec in specs)
            check_outputs(outputs, self.flight.receiver_rate_hz, self.second_receiver is not None)
        except ConfigError as exc:
            detail = exc.detail if exc.field == "--gps" else f"{exc.field} {exc.detail}"
            raise UsageError(f"--gps: {detail}") from None
        return dataclasses.replace(self, gps_outputs=outputs)

    def with_hil(self, url: str | None = None, lockstep: bool | None = None, timeout_s: float | None = None) -> "Scenario":
        """The command line's --hil [URL], --free-run and --hil-timeout over the scenario's [hil]."""
        hil = self.hil or HilConfig()
        changes: dict[str, Any] = {}
        if url is not None:
            changes["url"] = url
        if lockstep is not None:
            changes["lockstep"] = lockstep
        if timeout_s is not None:
            if not (math.isfinite(timeout_s) and timeout_s > 0):
                raise UsageError(f"--hil-timeout must be > 0 s, got {timeout_s!r}")
            changes["timeout_s"] = timeout_s
        return dataclasses.replace(self, hil=dataclasses.replace(hil, **changes))

    def resolved(self) -> dict[str, Any]:
        """The scenario as the run uses it: paths resolved, chains as per-step matrices. Infinite
        floats (a window without end, an offset without cap) stay floats: the run folder's
        :func:`jsbnav.records.summary.write_json` spells them as JSON can."""
        return {
            "file": str(self.path),
            "name": self.name,
            "description": self.description,
            "seed": self.seed,
            "flight": {
                "script": str(self.flight.script),
                "script_as_written": self.flight.script_as_written,
                "receiver_rate_hz": self.flight.receiver_rate_hz,
                "receiver_rate_hz_requested": self.flight.requested_rate_hz,
                "duration_s": self.flight.duration_s,
                "jsbsim_output": self.flight.jsbsim_output,
                "properties": dict(self.flight.properties),
            },
            "sns": {name: _params_dict(p, CHANNELS[name]) for name, p in self.sns.items()},
            "output": {"dir": self.output.dir, "plot": self.output.plot},
            "receiver": dataclasses.asdict(self.receiver),
            "mavlink": {**dataclasses.asdict(self.mavlink), "rates_hz": dict(self.mavlink.rates_hz),
                        "effective_rates_hz": self.mavlink.rates(self.flight.receiver_rate_hz)},
            "hil": None if self.hil is None else dataclasses.asdict(self.hil),
            SECOND_RECEIVER: None if self.second_receiver is None else {
                "sns": {name: _params_dict(p, CHANNELS[name]) for name, p in self.second_receiver.sns.items()},
                "receiver": dataclasses.asdict(self.second_receiver.receiver)},
            "px4": None if self.px4 is None else dataclasses.asdict(self.px4),
            "ardupilot": {"mission": None if self.ardupilot.mission is None else str(self.ardupilot.mission),
                          "lockstep": self.ardupilot.lockstep},
            "gps_output": [dataclasses.asdict(o) for o in self.gps_outputs],
        }


def _params_dict(p: SNSErrorParams, c: Channel) -> dict[str, Any]:
    pv = np.array(p.variance_chain.transition_matrix)
    pf = np.array(p.failure_chain.transition_matrix)
    return {
        "sample_period_s": p.sample_period_s,
        "tau_s": p.tau_s,
        "f": p.f,
        f"initial_error_{c.unit}": p.initial_fluctuation,
        "variance": {
            f"variance_{c.squared}": list(p.variance_states),
            f"std_{c.unit}": [math.sqrt(v) for v in p.variance_states],
            "transition_matrix": pv.tolist(),
            "initial_distribution": list(p.variance_chain.initial_distribution) if p.variance_chain.initial_distribution else None,
            "stationary_distribution": _maybe_stationary(pv),
        },
        "failure": {
            "transition_matrix": pf.tolist(),
            "initial_distribution": list(p.failure_chain.initial_distribution) if p.failure_chain.initial_distribution else None,
            "stationary_distribution": _maybe_stationary(pf),
            f"jump_std_{c.unit}": p.jump_intensity,
        },
        "scheduled_failure": [
            {"start_s": w.start_s, "end_s": w.end_s, f"jump_{c.unit}": w.jump} for w in p.schedule if isinstance(w, ScheduledFailure)
        ],
        "scheduled_variance": [
            {"start_s": w.start_s, "end_s": w.end_s, "state": w.state} for w in p.schedule if isinstance(w, ScheduledVariance)
        ],
    }


def _maybe_stationary(matrix: np.ndarray) -> list[float] | None:
    try:
        return markov.stationary_distribution(matrix).tolist()
    except ConfigError:
        return None  # reducible: no unique stationary distribution


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, resolve and validate a scenario file; raises :class:`ScenarioError`.

    ``overrides`` set dotted keys before validation (:func:`override`): campaign grids and
    regression suites vary a scenario this way, and a bad value is named like a bad file.
    """
    path = Path(path)
    label = str(path)
    data = load_toml(path)
    for key, value in (overrides or {}).items():
        data = override(data, key, value, label)
    base_dir = path.resolve().parent

    # The tables in the order they are checked: the first error a file has is the one reported.
    top = Table(data, "", label)
    name, description, seed = _meta(top.table("scenario") or Table({}, "scenario", label), path.stem)
    flight, info = _flight(top.table("flight", required=True), base_dir, label)
    sns = _channels(top.table("sns", required=True), flight.receiver_rate_hz, label)
    output = _output(top.table("output") or Table({}, "output", label))
    receiver = _receiver(top.table("receiver") or Table({}, "receiver", label), flight.receiver_rate_hz)
    second_t = top.table(SECOND_RECEIVER)
    second = None
    if second_t is not None:
        second = SecondReceiver(_channels(second_t.table("sns", required=True), flight.receiver_rate_hz, label, second=True),
                                _receiver(second_t, flight.receiver_rate_hz))
    mavlink = _mavlink(top.table("mavlink") or Table({}, "mavlink", label), flight.receiver_rate_hz)
    hil_t = top.table("hil")
    hil = _hil_flown(hil_t, base_dir, info, flight.receiver_rate_hz) if hil_t is not None else None
    px4_t = top.table("px4")
    px4 = _px4(px4_t, base_dir) if px4_t is not None else None
    ardupilot = _ardupilot(top.table("ardupilot") or Table({}, "ardupilot", label), base_dir)
    gps_outputs = load_outputs(top.tables("gps_output"), flight.receiver_rate_hz, second is not None)
    top.done()
    return Scenario(path, name, description, seed, flight, sns, output, receiver, mavlink, hil, second_receiver=second, px4=px4,
                    ardupilot=ardupilot, gps_outputs=gps_outputs)


def _meta(meta: Table, default_name: str) -> tuple[str, str, int]:
    """[scenario]: the name (it names the run folder), the description, the seed."""
    name = meta.string("name", default=default_name)
    if (not name or "/" in name or "\\" in name or name in (".", "..") or len(name) > 100
            or not name.isprintable() or name != name.strip()):
        raise meta.error(f"{meta.name('name')} must be a plain name of at most 100 printable characters, no / or \\ "
                         f"(it names the run folder), got {name[:120]!r}")
    description = meta.string("description", default="")
    if len(description) > MAX_DESCRIPTION:
        raise meta.error(f"{meta.name('description')} must be at most {MAX_DESCRIPTION} characters (it is copied into every "
                         f"summary.json), got {len(description)}")
    seed = meta.integer("seed", default=0, minimum=0)
    meta.done()
    return name, description, seed


def _flight(flight_t: Table, base_dir: Path, label: str) -> tuple[FlightConfig, ScriptInfo]:
    """[flight], with its script read: the aircraft found, the receiver rate as flown (a whole
    number of FDM steps a period; the default the nearest to 10 Hz), the duration within the script."""
    script_text = flight_t.string("script", required=True)
    requested_rate = flight_t.number("receiver_rate_hz", positive=True, maximum=10000.0)
    duration = flight_t.number("duration_s", positive=True)
    jsbsim_output = flight_t.boolean("jsbsim_output", False)
    properties = _properties(flight_t.table("properties"))
    flight_t.done()
    try:
        script = resolve_script(script_text, base_dir=base_dir)
        info = read_script(script)
        find_aircraft(info.aircraft, script)
        rate = info.nearest_flown_rate_hz(DEFAULT_RECEIVER_RATE_HZ) if requested_rate is None else info.flown_rate_hz(requested_rate)
    except FlightError as exc:
        raise ScenarioError(f"{label}: flight.script: {exc}") from None
    if duration is not None and duration > info.end_s:
        raise flight_t.error(f"{flight_t.name('duration_s')} = {duration:g} s is past the end of {script.name} ({info.end_s:g} s): "
                             "leave it out to fly the whole script")
    flown_s = info.end_s if duration is None else duration
    if 1.0 / rate > flown_s:
        raise flight_t.error(f"{flight_t.name('receiver_rate_hz')} = {rate:g} Hz: a receiver period of {1.0 / rate:g} s is longer "
                             f"than the flight ({flown_s:g} s), which would give a single sample")
    return FlightConfig(script, script_text, rate, duration, jsbsim_output, properties, requested_rate), info


def _properties(properties_t: Table | None) -> tuple[tuple[str, float], ...]:
    """[flight.properties]: JSBSim properties set before the flight, in the file's order."""
    if properties_t is None:
        return ()
    for prop in list(properties_t.data):
        if not prop or any(c.isspace() for c in prop):
            raise properties_t.error(f"{properties_t.name(prop)}: not a JSBSim property name")
        properties_t.number(prop, required=True)
    properties = tuple((prop, float(properties_t.data[prop])) for prop in properties_t.data)
    properties_t.done()
    return properties


def _output(out_t: Table) -> OutputConfig:
    """[output]: the run folder and the plot."""
    output = OutputConfig(dir=out_t.string("dir"), plot=out_t.boolean("plot", True))
    if output.dir == "":
        raise out_t.error(f"{out_t.name('dir')} must not be empty (leave it out for runs/NAME-seedSEED)")
    out_t.done()
    return output


def _hil_flown(hil_t: Table, base_dir: Path, info: ScriptInfo, rate_hz: float) -> HilConfig:
    """[hil], whose sensor rate must be a whole number of the flight's FDM steps."""
    hil = _hil(hil_t, base_dir)
    try:
        steps_per_frame(info.fdm_rate_hz, info.steps_per_sample(rate_hz), hil.sensor_rate_hz)
    except FlightError as exc:
        raise hil_t.error(str(exc)) from None
    return hil


def _ardupilot(ap_t: Table, base_dir: Path) -> ArduPilotConfig:
    """[ardupilot]: the mission file (it must exist) and the lockstep's mode."""
    mission = ap_t.string("mission")
    mission_path = None
    if mission is not None:
        mission_path = (base_dir / mission).resolve()
        if not mission_path.is_file():
            raise ap_t.error(f"{ap_t.name('mission')}: no mission file {mission_path}")
    lockstep = ap_t.string("lockstep", ArduPilotConfig.lockstep)
    if lockstep not in LOCKSTEP_MODES:
        raise ap_t.error(f"{ap_t.name('lockstep')} must be one of {', '.join(LOCKSTEP_MODES)}, got {lockstep!r}")
    ap_t.done()
    return ArduPilotConfig(mission_path, lockstep)


def _channels(sns_t: Table, rate: float, label: str, second: bool = False) -> dict[str, SNSErrorParams]:
    """The channels of one receiver's [sns] table, in CHANNELS' order; ground speed required."""
    sns = {}
    for channel in CHANNELS.values():
        t = sns_t.table(channel.name, required=channel is GROUND_SPEED)
        if t is not None:
            if second and channel is REFERENCE_SPEED:
                raise t.error(f"{t.key}: the reference speed is a meter of its own, not part of a receiver: give it in [sns]")
            sns[channel.name] = _channel(t, 1.0 / rate, label, channel)
    sns_t.done()
    return sns


def _px4(t: Table, base_dir: Path) -> Px4Config:
    """[px4]: jsbnav px4's ground station: parameters, takeoff, a mission."""
    d = Px4Config()
    params = t.string("params")
    waypoints: list[tuple[float, float]] = []
    if t.has("waypoints_ne_m"):
        rows = t.matrix("waypoints_ne_m")
        for i, row in enumerate(rows):
            if len(row) != 2 or not all(math.isfinite(x) and abs(x) <= 100_000.0 for x in row):
                raise t.error(f"{t.name('waypoints_ne_m')}[{i}] must be [north_m, east_m] within 100 km of the start, got {row!r}")
            waypoints.append((row[0], row[1]))
    config = Px4Config(
        params_file=str((base_dir / params).resolve()) if params else None,
        takeoff=t.boolean("takeoff", d.takeoff),
        ready_timeout_s=t.number("ready_timeout_s", d.ready_timeout_s, positive=True),
        waypoints_ne_m=tuple(waypoints),
        mission_altitude_m=t.number("mission_altitude_m", d.mission_altitude_m, positive=True),
        ulog=t.boolean("ulog", d.ulog),
        gcs_link_only=t.boolean("gcs_link_only", d.gcs_link_only),
    )
    if config.params_file is not None and not Path(config.params_file).is_file():
        raise t.error(f"{t.name('params')}: no PX4 parameter file {config.params_file!r}")
    if config.waypoints_ne_m and not config.takeoff:
        raise t.error(f"{t.name('waypoints_ne_m')} needs {t.name('takeoff')} = true: the mission follows the takeoff")
    t.done()
    return config


def _hil(t: Table, base_dir: Path) -> HilConfig:
    d = HilConfig()
    controls = t.string("controls")
    noise_t = t.table("noise") or Table({}, f"{t.key}.noise", t.file)
    dn = d.noise
    noise = SensorNoise(
        accel_mps2=noise_t.number("accel_mps2", dn.accel_mps2, minimum=0.0),
        gyro_rad_s=noise_t.number("gyro_rad_s", dn.gyro_rad_s, minimum=0.0),
        mag_gauss=noise_t.number("mag_gauss", dn.mag_gauss, minimum=0.0),
        pressure_hpa=noise_t.number("pressure_hpa", dn.pressure_hpa, minimum=0.0),
        temperature_c=noise_t.number("temperature_c", dn.temperature_c, minimum=0.0),
    )
    noise_t.done()
    field = None
    mag_t = t.table("magnetometer")
    if mag_t is not None:
        field = field_from_angles(
            mag_t.number("declination_deg", required=True, minimum=-180.0, maximum=180.0),
            mag_t.number("inclination_deg", required=True, minimum=-90.0, maximum=90.0),
            mag_t.number("strength_gauss", required=True, positive=True, maximum=1.0),
        )
        mag_t.done()
    config = HilConfig(
        url=t.string("url", d.url),
        lockstep=t.boolean("lockstep", d.lockstep),
        pipelined=t.boolean("pipelined", d.pipelined),
        timeout_s=t.number("timeout_s", d.timeout_s, positive=True),
        connect_timeout_s=t.number("connect_timeout_s", d.connect_timeout_s, positive=True),
        sensor_rate_hz=t.number("sensor_rate_hz", None, positive=True),
        state_quaternion=t.boolean("state_quaternion", d.state_quaternion),
        controls=str((base_dir / controls).resolve()) if controls else None,
        noise=noise,
        magnetic_field_ned_gauss=field,
    )
    if config.controls is not None and not Path(config.controls).is_file():
        raise t.error(f"{t.name('controls')}: no controls file {config.controls!r}")
    t.done()
    return config


def override(data: dict[str, Any], key: str, value: Any, label: str) -> dict[str, Any]:
    """A copy of the parsed file with dotted ``key`` set to ``value``; a whole-number part indexes
    an array of tables (``sns.ground_speed.scheduled_failure.0.jump_mps``). Missing tables are made."""
    import copy

    out = copy.deepcopy(data)
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ScenarioError(f"{label}: {key!r} is not a dotted scenario key (e.g. sns.ground_speed.tau_s)")
    node: Any = out
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"{label}: {key}: {'.'.join(parts[:i])} has {len(node)} entries, no entry {part}")
            node = node[int(part)]
        elif isinstance(node, dict):
            node = node.setdefault(part, {})
        else:
            raise ScenarioError(f"{label}: {key}: {'.'.join(parts[:i])} is a value, not a table")
        if not isinstance(node, (dict, list)):
            raise ScenarioError(f"{label}: {key}: {where} is a value, not a table")
    if isinstance(node, list):
        raise ScenarioError(f"{label}: {key}: {'.'.join(parts[:-1])} is an array of tables: name an entry by its index")
    node[parts[-1]] = value
    return out


def _receiver(t: Table, receiver_rate_hz: float) -> ReceiverConfig:
    d = ReceiverConfig()
    nominal = _quality(t, d.nominal_quality, min_fix_type=0)
    events = tuple(_receiver_event(e) for e in t.tables("event"))
    config = ReceiverConfig(
        *nominal,
        speed_accuracy_mps=t.number("speed_accuracy_mps", None, minimum=0.0),
        accuracy_follows_variance=t.boolean("accuracy_follows_variance", d.accuracy_follows_variance),
        position_follows_velocity=t.boolean("position_follows_velocity", d.position_follows_velocity),
        events=events,
        outages=_outage_chain(t.table("outages"), receiver_rate_hz),
        latency_s=t.number("latency_ms", 0.0, minimum=0.0, maximum=10_000.0) / 1000.0,
        jamming=jamming_config(t.table("jamming"), nominal, events),  # [receiver.jamming]: jsbnav.scenario_jamming
        **receiver_faults(t, receiver_rate_hz),  # spoofing, meaconing, time and output faults (jsbnav.fault_keys)
    )
    check_windows(t, config)
    t.done()
    return config


DEGRADED_DEFAULTS = ReceiverQuality(fix_type=2, satellites=5, hdop=3.0, vdop=5.0, horizontal_accuracy_m=8.0, vertical_accuracy_m=15.0)
"""What a degraded fix reports where its event does not say: a 2D fix of five satellites."""


def _quality(t: Table, d: ReceiverQuality, min_fix_type: int) -> ReceiverQuality:
    """What a receiver reports of its fix, [receiver]'s keys or a degraded event's, ``d`` where not given."""
    quality = ReceiverQuality(
        fix_type=t.integer("fix_type", d.fix_type, minimum=min_fix_type),
        satellites=t.integer("satellites", d.satellites, minimum=0),
        hdop=t.number("hdop", d.hdop, minimum=0.0),
        vdop=t.number("vdop", d.vdop, minimum=0.0),
        horizontal_accuracy_m=t.number("horizontal_accuracy_m", d.horizontal_accuracy_m, minimum=0.0),
        vertical_accuracy_m=t.number("vertical_accuracy_m", d.vertical_accuracy_m, minimum=0.0),
    )
    if quality.fix_type > 8:
        raise t.error(f"{t.name('fix_type')} must be a GPS_FIX_TYPE in 0..8, got {quality.fix_type}")
    if quality.satellites > 255:
        raise t.error(f"{t.name('satellites')} must be <= 255, got {quality.satellites}")
    return quality


def _receiver_event(t: Table) -> ReceiverEvent:
    kind = t.string("kind", required=True)
    if kind not in ("outage", "degraded"):
        raise t.error(f"{t.name('kind')} must be \"outage\" (no fix) or \"degraded\" (a worse fix), got {kind!r}")
    start = t.number("start_s", required=True, minimum=0.0)
    end = t.number("end_s", required=True, allow_inf=True)
    if not end > start:
        raise t.error(f"{t.name('end_s')} must be > start_s ({start!r}), got {end!r}")
    if kind == "outage":
        event = ReceiverEvent(kind, start, end, time_to_fix_s=t.number("time_to_fix_s", 0.0, minimum=0.0))
    else:
        event = ReceiverEvent(kind, start, end, quality=_quality(t, DEGRADED_DEFAULTS, min_fix_type=2))
    t.done()  # an outage's table with a degraded fix's keys (or the reverse) is an unknown key here
    return event


def _outage_chain(t: Table | None, receiver_rate_hz: float) -> OutageChain | None:
    if t is None:
        return None
    chain = OutageChain(
        mean_time_between_s=t.number("mean_time_between_s", required=True, positive=True),
        mean_duration_s=t.number("mean_duration_s", required=True, positive=True),
        time_to_fix_s=t.number("time_to_fix_s", 0.0, minimum=0.0),
    )
    t.done()
    try:  # the receiver's own conversion (sns.receiver.Receiver), so that what loads also flies
        markov.transition_matrix_from_dwell_times((chain.mean_time_between_s, chain.mean_duration_s), 1.0 / receiver_rate_hz, t.key)
    except ConfigError as exc:
        raise t.error(str(exc)) from None
    return chain


def _mavlink(t: Table, receiver_rate_hz: float) -> MavlinkConfig:
    outputs = t.raw("outputs", [])
    if not isinstance(outputs, list) or not all(isinstance(u, str) and u for u in outputs):
        raise t.error(f"{t.name('outputs')} must be a list of connection strings, e.g. [\"udpout:127.0.0.1:14550\"], got {outputs!r}")
    rates_t = t.table("rates_hz")
    rates = []
    if rates_t is not None:
        for name in list(rates_t.data):
            if name not in MESSAGES:
                raise rates_t.error(f"{rates_t.name(name)} is not a message jsbnav sends (one of {', '.join(MESSAGES)})")
            rates.append((name, rates_t.number(name, minimum=0.0)))
        rates_t.done()
    try:
        config = MavlinkConfig(
            profile=t.string("profile", "generic"),
            outputs=tuple(outputs),
            system_id=t.integer("system_id", 1),
            component_id=t.integer("component_id"),
            start_time_utc=t.string("start_time_utc", MavlinkConfig.start_time_utc),
            ground_truth=t.boolean("ground_truth", True),
            ground_truth_on_links=t.boolean("ground_truth_on_links", False) if "ground_truth_on_links" in t.data else None,
            rates_hz=tuple(rates),
            tlog=t.boolean("tlog", True),
        )
        config.rates(receiver_rate_hz)
    except ConfigError as exc:
        raise t.error(f"{t.key}.{exc.field} {exc.detail}") from None
    t.done()
    return config


def _channel(t: Table, dt: float, label: str, c: Channel) -> SNSErrorParams:
    """One channel's error model, its keys in the channel's unit, with chains converted for dt."""
    u, u2 = c.unit, c.squared
    tau = t.number("tau_s", required=True, positive=True)
    initial = t.number(f"initial_error_{u}")

    var_t = t.table("variance", required=True)
    which = var_t.exclusive(f"std_{u}", f"variance_{u2}")
    if which is None:
        raise var_t.error(f"{var_t.key} needs std_{u} (standard deviations, {c.unit_text}) or variance_{u2} (variances, ({c.unit_text})^2)")
    values = var_t.numbers(which, minimum=0.0)
    states = tuple(v * v for v in values) if which == f"std_{u}" else tuple(values)
    states_key = f"variance.{which}"  # below the channel table, like the model's field names
    variance_chain = _chain(var_t, len(states), dt, dwell_key="mean_dwell_s", default=FIXED_VARIANCE, states_key=states_key)
    var_t.done()

    fail_t = t.table("failure")
    if fail_t is None:
        failure_chain, jump = NO_FAILURES, 0.0
    else:
        jump = fail_t.number(f"jump_std_{u}", default=0.0, minimum=0.0)
        failure_chain = _failure_chain(fail_t, dt)
        fail_t.done()

    schedule: list[ScheduledFailure | ScheduledVariance] = []
    for w in t.tables("scheduled_failure"):
        start = w.number("start_s", required=True, minimum=0.0)
        end = w.number("end_s", required=True, allow_inf=True)
        if not end > start:
            raise w.error(f"{w.name('end_s')} must be > start_s ({start!r}), got {end!r}")
        jump_given = w.number(f"jump_{u}")
        w.done()
        if jump_given is None and jump == 0.0:
            raise w.error(
                f"{w.name(f'jump_{u}')} is not given, so the jump would be drawn as r n_m (9), "
                f"but {t.key}.failure.jump_std_{u} is 0: give jump_{u}, or jump_std_{u} > 0"
            )
        schedule.append(ScheduledFailure(start, end, jump_given))
    for w in t.tables("scheduled_variance"):
        start = w.number("start_s", required=True, minimum=0.0)
        end = w.number("end_s", required=True, allow_inf=True)
        if not end > start:
            raise w.error(f"{w.name('end_s')} must be > start_s ({start!r}), got {end!r}")
        state = w.integer("state", required=True, minimum=0)
        if state >= len(states):
            raise w.error(f"{w.name('state')} must be a variance state index in 0..{len(states) - 1} (0-based into {t.key}.{states_key}), got {state}")
        schedule.append(ScheduledVariance(start, end, state))
        w.done()
    t.done()

    try:
        return SNSErrorParams(
            sample_period_s=dt,
            tau_s=tau,
            variance_states=states,
            variance_chain=variance_chain,
            failure_chain=failure_chain,
            jump_intensity=jump,
            initial_fluctuation=initial,
            schedule=tuple(schedule),
        )
    except ConfigError as exc:
        # The model's field names -> the scenario keys they come from (below the channel table).
        keys = {
            "variance.states": states_key,
            "failure.jump_std": f"failure.jump_std_{u}",
            "initial_error": f"initial_error_{u}",
            "scheduled_failure.jump": f"scheduled_failure.jump_{u}",
        }
        raise ScenarioError(f"{label}: {t.key}.{keys.get(exc.field, exc.field)} {exc.detail}") from None


def _chain(t: Table, n: int, dt: float, dwell_key: str, default: MarkovChainParams, states_key: str) -> MarkovChainParams:
    which = t.exclusive("transition_matrix", dwell_key)
    try:
        if which == "transition_matrix":
            matrix = markov.validate_transition_matrix(t.matrix(which), t.name(which), n_states=n)
        elif which == dwell_key:
            jumps = t.matrix("jump_matrix") if t.has("jump_matrix") else None
            dwell = t.numbers(dwell_key, positive=True, allow_inf=True)
            if len(dwell) != n:
                raise t.error(f"{t.name(dwell_key)} must have {n} entries, one per state of {states_key}, got {len(dwell)}")
            matrix = markov.transition_matrix_from_dwell_times(dwell, dt, t.name(dwell_key), jump_matrix=jumps)
        else:
            if n > 1:
                raise t.error(f"{t.key} has {n} states: give transition_matrix (per step) or {dwell_key} (seconds)")
            matrix = np.array(default.transition_matrix)
        if which != dwell_key and t.has("jump_matrix"):
            raise t.error(f"{t.name('jump_matrix')} goes with {t.name(dwell_key)}")
        initial = None
        if t.has("initial_distribution"):
            initial = markov.validate_distribution(t.numbers("initial_distribution", minimum=0.0), t.name("initial_distribution"), n)
        else:
            markov.stationary_distribution(matrix, t.name(which or "transition_matrix"))
    except ConfigError as exc:
        raise t.error(str(exc)) from None
    return MarkovChainParams(tuple(map(tuple, matrix.tolist())), None if initial is None else tuple(initial.tolist()))


def _failure_chain(t: Table, dt: float) -> MarkovChainParams:
    dwell_keys = ("mean_time_between_failures_s", "mean_time_to_recover_s")
    given = [k for k in dwell_keys if t.has(k)]
    if t.has("transition_matrix") and given:
        raise t.error(f"give either {t.name('transition_matrix')} or {' and '.join(t.name(k) for k in dwell_keys)}, not both")
    if given and len(given) != 2:
        missing = next(k for k in dwell_keys if k not in given)
        raise t.error(f"{t.name(given[0])} needs {t.name(missing)} too")
    if given:
        between = t.number(dwell_keys[0], positive=True, allow_inf=True)
        recover = t.number(dwell_keys[1], positive=True)
        matrix = markov.transition_matrix_from_dwell_times([between, recover], dt, t.name(dwell_keys[0]))
    elif t.has("transition_matrix"):
        try:
            matrix = markov.validate_transition_matrix(t.matrix("transition_matrix"), t.name("transition_matrix"), n_states=2)
        except ConfigError as exc:
            raise t.error(str(exc)) from None
    else:
        matrix = np.array(NO_FAILURES.transition_matrix)
    initial = None
    try:
        if t.has("initial_distribution"):
            initial = markov.validate_distribution(t.numbers("initial_distribution", minimum=0.0), t.name("initial_distribution"), 2)
        else:
            markov.stationary_distribution(matrix, t.name("transition_matrix"))
    except ConfigError as exc:
        raise t.error(str(exc)) from None
    return MarkovChainParams(tuple(map(tuple, matrix.tolist())), None if initial is None else tuple(initial.tolist()))

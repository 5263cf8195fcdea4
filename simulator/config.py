"""Scenario and person descriptions: TOML files validated once, typed objects inside.

Everything that describes the world (room, materials, nodes, scatterers, radio impairments) or a
walker (body size, reflectivity, gait) lives in a data file under `scenarios/` or `people/`; the
code holds no layout. `load_scenario("office")` reads `simulator/scenarios/office.toml`; a path to
a TOML file works too, so a user can describe another room without touching the package.
"""

from __future__ import annotations

import math
import tomllib
from functools import cached_property
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pcc.constants import FIRST_PATH_TAP
from pcc.dataset import NodeInfo
from pcc.errors import UserError

_HERE = Path(__file__).resolve().parent
SCENARIO_DIR = _HERE / "scenarios"
PEOPLE_DIR = _HERE / "people"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Surfaces(_Model):
    """Amplitude reflection coefficients (|Gamma| at normal incidence, 4.5 GHz) of the six planes."""

    x_min: float = Field(ge=0, le=1)
    x_max: float = Field(ge=0, le=1)
    y_min: float = Field(ge=0, le=1)
    y_max: float = Field(ge=0, le=1)
    floor: float = Field(ge=0, le=1)
    ceiling: float = Field(ge=0, le=1)


class Roughness(_Model):
    """Surface height standard deviation (m) of the six planes, for the Rayleigh roughness factor."""

    x_min: float = Field(default=0.0, ge=0, le=0.05)
    x_max: float = Field(default=0.0, ge=0, le=0.05)
    y_min: float = Field(default=0.0, ge=0, le=0.05)
    y_max: float = Field(default=0.0, ge=0, le=0.05)
    floor: float = Field(default=0.0, ge=0, le=0.05)
    ceiling: float = Field(default=0.0, ge=0, le=0.05)


class Room(_Model):
    size_m: tuple[float, float, float]
    reflection: Surfaces
    #: rough surfaces reflect less specularly: |Gamma| x exp(-8 (pi h cos(theta) / lambda)^2)
    roughness_m: Roughness = Roughness()
    #: the reflection order of the image-source model (0, 1 or 2)
    max_order: int = Field(default=2, ge=0, le=2)


class Diffuse(_Model):
    """The room's diffuse (reverberant) multipath: what walls, furniture and higher-order bounces
    scatter into every direction (room electromagnetics: Andersen et al., IEEE AP Magazine 49(2),
    2007; Steinboeck et al., IEEE TAP 61(1), 2013). Its power delay density after the direct path is
    G0 exp(-tau / T), G0 = c lambda^2 / (8 pi V) for isotropic antennas, T = 4 V / (c A absorption)
    (Sabine); `simulator/diffuse.py` draws one fixed realisation of it per link."""

    #: mean absorption coefficient of the room's surfaces (Sabine): sets the reverberation time
    absorption: float = Field(default=0.0, ge=0.0, le=1.0)
    #: level of the tail relative to the isotropic G0 (antenna patterns and efficiency), dB
    level_db: float = Field(default=0.0, ge=-40.0, le=20.0)
    #: the tail builds up over this many ns after the direct path (1 - exp(-x / rise))
    rise_ns: float = Field(default=0.0, ge=0.0, le=50.0)
    #: components per ns of the realisation (dense enough to look continuous at 500 MHz)
    density_per_ns: float = Field(default=2.0, gt=0.0, le=20.0)
    #: share of the diffuse power scattered by furniture (moved by a session's clutter jitter)
    furniture_share: float = Field(default=0.5, ge=0.0, le=1.0)
    seed: int = 0


class Mover(_Model):
    """Something in (or just outside) the room that moves by itself a little: a point scatterer
    whose distance along `direction` changes with time, seen through `wall_loss_db` (two ways)."""

    name: str
    kind: Literal["sway", "rotor", "breathing"]
    x: float
    y: float
    z: float
    rcs_m2: float = Field(gt=0, le=20)
    #: displacement scale: std of a sway, amplitude of breathing, radius of a rotor's blades (m)
    displacement_m: float = Field(ge=0, le=1.0)
    #: correlation time of a sway, period of breathing, rotation period of a rotor (s)
    period_s: float = Field(gt=0, le=60)
    direction_deg: float = 0.0
    wall_loss_db: float = Field(default=0.0, ge=0, le=60)



class Liveliness(_Model):
    """How lively the empty room is (`simulator/liveliness.py`): small motions (`movers`), a share
    of the diffuse tail that moves (things nobody named: leaves, papers, people elsewhere), and the
    receiver's gain steps. `level` scales all of them: 0 a perfectly still room, 1 the lively end
    of real rooms (simulator/README.md, "Liveliness")."""

    level: float = Field(default=0.0, ge=0.0, le=1.0)
    #: at level 1: share of each link's diffuse power that moves, and its correlation time
    dynamic_share: float = Field(default=0.0, ge=0.0, le=1.0)
    dynamic_tau_s: float = Field(default=1.0, gt=0.0, le=60.0)
    #: at level 1: the level control's gain step (dB) and how often a link's gain steps (per s)
    gain_step_db: float = Field(default=0.0, ge=0.0, le=6.0)
    gain_step_rate_hz: float = Field(default=0.0, ge=0.0, le=40.0)
    movers: list[Mover] = Field(default_factory=list)
    seed: int = 0


class Zone(_Model):
    x_m: tuple[float, float]
    y_m: tuple[float, float]


class Node(_Model):
    id: int = Field(ge=0)
    role: Literal["transceiver", "receiver"]
    x: float
    y: float
    z: float

    def info(self) -> NodeInfo:
        return NodeInfo(self.id, self.role, self.x, self.y, self.z)


class Scatterer(_Model):
    """A static point scatterer (whiteboard, monitor, window sill): its reflectivity is given as a
    bistatic radar cross-section, the same equation as the body's echo."""

    name: str
    x: float
    y: float
    z: float
    rcs_m2: float = Field(gt=0, le=50)


class Clutter(_Model):
    """Many weak, seeded point scatterers (furniture, cables): the diffuse multipath tail."""

    count: int = Field(default=0, ge=0)
    seed: int = 0
    rcs_range_m2: tuple[float, float] = (0.01, 0.2)
    z_range_m: tuple[float, float] = (0.3, 2.5)
    #: clutter keeps this far from the walking zone and from every node
    zone_margin_m: float = 0.5
    node_clearance_m: float = 1.0
    #: a session's day-to-day jitter of every clutter point (standard deviation per axis), and its seed
    jitter_m: float = Field(default=0.0, ge=0, le=0.5)
    jitter_seed: int = 0


class Door(_Model):
    """A door leaf hinged at (hinge_x, hinge_y): closed it lies flush along the wall towards
    `closed_towards_deg` and adds no path; opened by an angle it reflects like a point scatterer at
    the leaf's centre whose RCS grows as sin^2 of the opening (sessions open, close or move it)."""

    hinge_x: float
    hinge_y: float
    closed_towards_deg: float
    #: the direction (deg from closed) in which it opens into the room: +90 or -90
    opens_deg: float = 90.0
    width_m: float = Field(default=0.9, gt=0.3, lt=2.0)
    z_m: float = 1.0
    rcs_m2: float = Field(default=1.5, gt=0, le=20)

    def swept_area(self, n_arc: int = 16) -> list[tuple[float, float]]:
        """The floor the leaf sweeps from closed to fully open, [(x, y), ...]: what an installer
        marks as a place where something moves by itself (gateway `presence_ignore_areas_m`)."""
        closed = math.radians(self.closed_towards_deg)
        arc = [closed + math.radians(self.opens_deg) * i / (n_arc - 1) for i in range(n_arc)]
        return [(self.hinge_x, self.hinge_y)] + [
            (self.hinge_x + self.width_m * math.cos(a), self.hinge_y + self.width_m * math.sin(a)) for a in arc]


class PulseComponent(_Model):
    delay_ns: float
    amplitude: float


class Radio(_Model):
    """The DW1000 receiver chain and its impairments (DW1000 User Manual; calibrated: simulator/README.md)."""

    carrier_hz: float = 4_492.8e6
    bandwidth_hz: float = 499.2e6
    #: raised-cosine roll-off of each pulse component
    pulse_rolloff: float = Field(default=0.5, ge=0, le=1)
    #: the received pulse: raised-cosine components (the antenna and front end ring after the first)
    pulse: list[PulseComponent] = Field(default_factory=lambda: [PulseComponent(delay_ns=0.0, amplitude=1.0)])
    preamble_symbols: int = 128
    rxpacc_nominal: int = 118
    #: probability that RXPACC differs from nominal by +-1..2 in one report
    rxpacc_spread_prob: float = 0.05
    #: first-path window index: the tap at floor(FP_INDEX/64) sits here in every window
    first_path_tap: int = Field(default=FIRST_PATH_TAP, ge=1, le=40)
    #: mean absolute accumulator tap of the first path, and its spread between reports
    first_path_abs_tap: float = 748.0
    first_path_abs_spread_taps: float = 2.3
    #: where the window is cut: this many taps before the line-of-sight pulse centre (the leading
    #: edge) when the detector is off; the detector's search starts from there
    leading_edge_lead_taps: float = 1.0
    #: leading-edge jitter, standard deviation in taps
    leading_edge_jitter_taps: float = 0.12
    #: level control target: the line-of-sight window peak in accumulator units at rxpacc_nominal
    agc_peak_acc: float = 7600.0
    #: the level control holds the peak up to the strength of a free-space path this long; weaker
    #: windows (long or blocked links) get the maximum gain and come out below the target
    agc_range_m: float = Field(default=10.0, gt=0.5)
    #: per-packet error of the level control (dB, standard deviation)
    agc_error_db_sigma: float = Field(default=0.12, ge=0)
    #: accumulator noise that scales with the signal (per I/Q component at the target peak)
    noise_sigma_acc: float = 68.0
    #: receiver (thermal) noise per I/Q component at the maximum gain; it scales with the gain
    noise_floor_sigma_acc: float = Field(default=0.0, ge=0)
    #: complex correlation of the noise between neighbouring taps comes from a 2-tap filter [1, b]
    noise_tap_filter: float = Field(default=0.0, ge=0, le=1)
    #: impulsive noise: this fraction of taps gets `noise_impulse_scale` x the noise (heavier tails)
    noise_impulse_prob: float = Field(default=0.0, ge=0, le=0.5)
    noise_impulse_scale: float = Field(default=1.0, ge=1)
    #: fixed spurs: every `noise_spur_period_taps`-th accumulator tap carries extra noise of this
    #: power, relative to the signal-following part and to the thermal part (the captures: tap 63 k)
    noise_spur_period_taps: int = Field(default=63, ge=2)
    noise_spur_signal_power: float = Field(default=0.0, ge=0)
    noise_spur_thermal_power: float = Field(default=0.0, ge=0)
    #: this share of the impulsive taps falls on a fixed run of accumulator taps per link (seeded)
    noise_impulse_fixed_share: float = Field(default=0.0, ge=0, le=1)
    noise_impulse_fixed_taps: int = Field(default=8, ge=1, le=64)
    #: STD_NOISE register = rms |noise| / this ratio (from the real captures)
    std_noise_ratio: float = 2.03
    #: LDE threshold = max(lde_noise_multiplier x STD_NOISE, lde_peak_fraction x peak) (the captures)
    lde_noise_multiplier: float = Field(default=25.0, gt=0)
    lde_peak_fraction: float = Field(default=0.0, ge=0, lt=1)
    #: FP_INDEX sits this many taps after the threshold crossing (fitted to the captures)
    lde_offset_taps: float = 0.0
    #: the detector looks this many taps back from the peak for the first crossing
    lde_search_back_taps: int = Field(default=16, ge=1, le=40)
    gain_offset_db_sigma: float = 1.0
    gain_offset_seed: int = 0
    gain_drift_db_sigma: float = 0.4
    gain_drift_tau_s: float = 120.0
    #: lost reports: a two-state (Gilbert) chain per link; the long-run loss of a clear link, the
    #: mean burst length, and the loss while the body blocks the line of sight by loss_block_db
    lost_report_prob: float = Field(default=0.005, ge=0, lt=1)
    loss_burst_frames: float = Field(default=1.0, ge=1.0)
    lost_report_prob_blocked: float = Field(default=0.005, ge=0, lt=1)
    loss_block_db: float = Field(default=10.0, gt=0)


class MoveChange(_Model):
    kind: Literal["move"]
    object: str
    dx_m: float = 0.0
    dy_m: float = 0.0


class RemoveChange(_Model):
    kind: Literal["remove"]
    object: str


class AddChange(_Model):
    kind: Literal["add"]
    name: str
    x: float
    y: float
    z: float
    rcs_m2: float = Field(gt=0, le=50)


class ClutterJitterChange(_Model):
    kind: Literal["clutter_jitter"]
    sigma_m: float = Field(ge=0, le=0.5)
    seed: int = 0


class DoorChange(_Model):
    kind: Literal["door"]
    state: Literal["closed", "open", "moving"]
    #: opening of an open door, or the opening a moving door swings to
    angle_deg: float = Field(default=90.0, ge=0, le=180)
    #: a moving door toggles between closed and open about this often, each swing taking swing_s
    toggle_every_s: float = Field(default=90.0, gt=1)
    swing_s: float = Field(default=2.0, gt=0)
    seed: int = 0


class NodeGainChange(_Model):
    kind: Literal["node_gain"]
    node: int
    gain_db: float = Field(ge=-10, le=10)


Change = Annotated[MoveChange | RemoveChange | AddChange | ClutterJitterChange | DoorChange | NodeGainChange,
                   Field(discriminator="kind")]


class Scenario(_Model):
    name: str
    description: str = ""
    room: Room
    zone: Zone
    nodes: list[Node]
    links: list[str]
    scatterers: list[Scatterer] = Field(default_factory=list)
    clutter: Clutter = Clutter()
    diffuse: Diffuse = Diffuse()
    liveliness: Liveliness = Liveliness()
    radio: Radio = Radio()
    door: Door | None = None
    #: changes to the room this scenario names itself (simulator/session.py), applied in every session
    changes: list[Change] = Field(default_factory=list)

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        ids = {n.id for n in self.nodes}
        if len(ids) != len(self.nodes):
            raise ValueError("node ids must be unique")
        for link in self.links:
            tx, rx = _parse_link(link)
            if tx not in ids or rx not in ids or tx == rx:
                raise ValueError(f"link {link!r} needs two different known nodes")
        sx, sy, sz = self.room.size_m
        for n in self.nodes:
            if not (0 < n.x < sx and 0 < n.y < sy and 0 < n.z < sz):
                raise ValueError(f"node {n.id} lies outside the room")
        (x0, x1), (y0, y1) = self.zone.x_m, self.zone.y_m
        if not (0 < x0 < x1 < sx and 0 < y0 < y1 < sy):
            raise ValueError("the walking zone must lie inside the room")
        return self

    def node(self, node_id: int) -> Node:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    @cached_property
    def node_infos(self) -> list[NodeInfo]:
        return [n.info() for n in self.nodes]


class Gait(_Model):
    """How a person walks: what the walker and the foot-PDR model need."""

    preferred_speed_mps: float = Field(gt=0.2, lt=2.5)
    speed_variability: float = Field(default=0.15, ge=0, le=0.6)
    #: stride (two steps) at the preferred speed
    stride_length_m: float = Field(gt=0.5, lt=2.2)
    #: fraction of a gait cycle the foot is on the ground
    stance_fraction: float = Field(default=0.6, gt=0.3, lt=0.8)
    max_turn_rate_dps: float = 120.0
    #: mean rate of pauses, and their duration range
    pause_rate_hz: float = 0.04
    pause_duration_s: tuple[float, float] = (1.0, 3.0)
    #: standard deviation of a smooth random turn rate (deg/s, 1.5 s correlation): how wavy a walk is
    heading_wander_dps: float = 8.0
    max_accel_mps2: float = 0.8


class Body(_Model):
    radius_m: float = Field(gt=0.05, lt=0.5)
    height_m: float = Field(gt=1.0, lt=2.3)
    #: mean bistatic RCS, and the relative front/side variation: RCS = mean (1 + k cos 2(psi - heading))
    rcs_m2: float = Field(gt=0.05, lt=5.0)
    rcs_aspect_variation: float = Field(default=0.5, ge=0, lt=1)
    #: relative RCS modulation by the swinging limbs at the step frequency
    rcs_gait_modulation: float = Field(default=0.1, ge=0, lt=0.5)


class PdrErrors(_Model):
    """Foot-mounted ZUPT PDR errors (simulator/README.md gives the studies behind the values)."""

    scale_error_range: tuple[float, float] = (0.01, 0.03)
    heading_drift_dpm_sigma: float = 3.0
    heading_random_walk_dpsm: float = 0.5
    noise_swing_mps: float = 0.04
    noise_stance_mps: float = 0.005


class Person(_Model):
    name: str
    description: str = ""
    body: Body
    gait: Gait
    pdr: PdrErrors = PdrErrors()

    # Flat names for the foot-IMU simulator and other readers.
    @property
    def stride_length_m(self) -> float:
        return self.gait.stride_length_m

    @property
    def stance_fraction(self) -> float:
        return self.gait.stance_fraction

    @property
    def preferred_speed_mps(self) -> float:
        return self.gait.preferred_speed_mps

    @property
    def reference_speed_mps(self) -> float:
        return self.gait.preferred_speed_mps

    @property
    def height_m(self) -> float:
        return self.body.height_m


def _parse_link(link: str) -> tuple[int, int]:
    try:
        tx, rx = link.split("-")
        return int(tx), int(rx)
    except ValueError as exc:
        raise ValueError(f"link {link!r} is not 'tx-rx'") from exc


def parse_link(link: str) -> tuple[int, int]:
    """'0-4' -> (0, 4)."""
    return _parse_link(link)


def _available(folder: Path) -> list[str]:
    return sorted(p.stem for p in folder.glob("*.toml"))


def _load(kind: str, name: str, folder: Path, model: type[_Model]):
    path = Path(name)
    if path.suffix != ".toml":
        path = folder / f"{name}.toml"
    if not path.is_file():
        raise UserError(f"unknown {kind} {name!r}: choose one of {', '.join(_available(folder))} or give a .toml file")
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"cannot read {kind} file {path}: {exc}") from exc
    data.setdefault("name", path.stem)
    base = data.pop("base", None)
    if base is not None:  # a variant of another file of the same folder: its tables, these on top
        if Path(str(base)).stem == path.stem:
            raise UserError(f"invalid {kind} file {path}: base {base!r} is the file itself")
        data = _merged(_load(kind, str(base), folder, model).model_dump(), data)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise UserError(f"invalid {kind} file {path}: {where}: {first['msg']}") from exc


def _merged(base: dict, over: dict) -> dict:
    """`over` on top of `base`, tables merged key by key (lists and values replaced)."""
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_scenario(name: str | Scenario = "office", *, liveliness: float | None = None) -> Scenario:
    """A scenario by name (`simulator/scenarios/NAME.toml`) or path; UserError if unknown. A file
    may start from another (`base = "office"`) and change only some tables. `liveliness` overrides
    the scenario's liveliness level (0 still .. 1 the lively end)."""
    scen = name if isinstance(name, Scenario) else _load("scenario", str(name), SCENARIO_DIR, Scenario)
    return scen if liveliness is None else with_liveliness(scen, liveliness)


def with_liveliness(scenario: Scenario, level: float) -> Scenario:
    """The scenario at another liveliness level; UserError outside [0, 1]."""
    if not (0.0 <= float(level) <= 1.0):
        raise UserError(f"--liveliness must be in [0, 1] (0 a still room, 1 the lively end), got {level}")
    return scenario.model_copy(update={"liveliness": scenario.liveliness.model_copy(update={"level": float(level)})})


def load_person(name: str | Person = "P0") -> Person:
    """A person by name (`simulator/people/NAME.toml`) or path; UserError if unknown."""
    if isinstance(name, Person):
        return name
    return _load("person", str(name), PEOPLE_DIR, Person)


def available_scenarios() -> list[str]:
    return _available(SCENARIO_DIR)


def available_people() -> list[str]:
    return _available(PEOPLE_DIR)

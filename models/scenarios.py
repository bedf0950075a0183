"""Named palpation scenarios: the organ, its stiff features and pose, the probe and sensor.

A scenario is a dataclass loaded with ``yaml_load_typed`` from a YAML file of
named scenarios (``models/scenarios.yaml`` holds the paper's four). SI units
throughout, each field's unit in its name; poses are Drake ``Transform``
schemas (``rotation: !Rpy { deg: [...] }`` is Rz(yaw) Ry(pitch) Rx(roll), the
paper's theta_z, theta_y, theta_x convention).

Frames: W the world, which is the robot (tool) frame R of the paper; C the
organ's CAD frame. ``X_CR`` is the true registration (the pose of R in C,
what the CMU estimates); the organ is placed in the world at X_WC = X_CR^-1.
"""

import dataclasses
import os
import typing
from dataclasses import dataclass, field

import numpy as np
import trimesh
from pydrake.common import RandomGenerator
from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_load, yaml_load_typed
from pydrake.lcm import DrakeLcmParams
from pydrake.multibody.plant import MultibodyPlantConfig

from models import organs
from models.cad import CadConfig
from models.errors import ScenarioError
from systems.estimation.constants import HARDWARE_LEVELS, SERVO_CLOCKS
from systems.estimation.loop import EstimatorConfig
from systems.estimation.textfile import read_text_file
from systems.procedure import ProbingConfig

SCENARIOS_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scenarios.yaml")
FEATURE_KINDS = ("blob", "tube", "prism")


@dataclass
class StiffFeature:
    # blob (an ellipsoid: a tumour), tube (an artery along a polyline) or
    # prism (a polygon extruded into the organ: the paper's triangle).
    kind: str = "blob"
    # Hydroelastic modulus of the feature's own pressure field, Pa.
    modulus_Pa: float = 1e6
    # From the organ's surface down to the feature's top, along the normal, m.
    burial_depth_m: float = 1e-3
    # blob: (x, y) in the organ frame C of the surface point above its centre, m.
    center_xy_m: list[float] = field(default_factory=list)
    # blob: semi-axes (a, b, c), c along the surface normal, m.
    semi_axes_m: list[float] = field(default_factory=list)
    # tube: its centre line's (x, y) points in the organ frame C, m.
    path_xy_m: list[list[float]] = field(default_factory=list)
    # tube: its radius, m.
    radius_m: float = 0.0
    # prism: the polygon's (x, y) vertices in the organ frame C, m.
    polygon_xy_m: list[list[float]] = field(default_factory=list)
    # prism: how deep it extends below its top, m.
    thickness_m: float = 0.0


@dataclass
class OrganConfig:
    # A generated organ (see models.organs.GENERATED), or "" to read mesh_file.
    generator: str = "silicone_phantom"
    # A closed surface mesh (OBJ, STL or PLY) to use instead of a generator;
    # a relative path is relative to the scenario file.
    mesh_file: str = ""
    # Multiplies the mesh file's coordinates into m (1e-3 for a file in mm).
    mesh_scale: float = 1.0
    # Applied to the scaled mesh file to express it in the organ frame C,
    # whose +z is up out of the probed top (e.g. to turn a +y-up file).
    mesh_transform: Transform = field(default_factory=Transform)
    # Hydroelastic modulus E of the base tissue, Pa. The stiffness a probe
    # reads is about pi (E / H) R d: H is the organ's largest inner distance.
    base_modulus_Pa: float = 1.5e5
    # Hunt-Crossley dissipation of the tissue and the probe, s/m.
    dissipation_s_per_m: float = 1.0
    # Largest tetrahedron of the tissue mesh, m^3.
    max_tet_volume_m3: float = 1e-6
    # The tetrahedralizer: ftetwild (MPL-2.0, the default) or tetgen
    # (AGPL-3.0 core, an opt-in extra; see models/tetmesh.py).
    mesher: str = "ftetwild"
    # Stiff features under the surface.
    features: list[StiffFeature] = field(default_factory=list)


@dataclass
class ProbeConfig:
    # Radius of the rigid probe ball, m (the paper: 9 mm silicone, 6.3 mm liver).
    radius_m: float = 9e-3
    # Tessellation of the ball's rigid hydroelastic surface, m. Its facets
    # read the touch late by up to their sag, by direction (0.024 mm at 1 mm,
    # 0.06 mm at 2 mm); on a 15 mm curvature radius a 2 mm hint cost the
    # noise-free registration 0.65 mm, 1 mm 0.08 mm.
    resolution_hint_m: float = 1e-3
    # Gains of the robot's built-in joint PD, N/m and N s/m.
    kp_N_per_m: float = 2e6
    kd_N_s_per_m: float = 2e4


@dataclass
class SensorConfig:
    # Standard deviation of the measured ball position's noise, m.
    position_noise_m: float = 0.0
    # Standard deviation of the measured force's noise, N (per axis).
    force_noise_N: float = 0.0
    # Constant offsets added to the measured position (m) and force (N).
    position_bias_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    force_bias_N: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Range of the force sensor, N per axis (beyond it the reading clips).
    force_saturation_N: float = 20.0
    # Sampling period of the sensors, s.
    period_s: float = 1e-3
    # Seed of the sensor noise.
    seed: int = 0


@dataclass
class HardwareConfig:
    """How the station reaches a real robot (``palpate run --hardware``)."""

    # The robot's LCM bus, as Drake's hardware stations name one: its URL
    # (Drake's default with ttl=0: multicast that stays on this machine; a
    # real robot's bus names its interface) and a channel suffix.
    lcm: DrakeLcmParams = field(
        default_factory=lambda: DrakeLcmParams(lcm_url="udpm://239.255.76.67:7667?ttl=0")
    )
    # The interface level: probe (the robot's controller carries out the
    # paper's four steps and answers each target with a record) or servo
    # (the station's sequencer and force controller send Cartesian
    # setpoints and read the measured pose and wrench at the control rate).
    level: str = "probe"
    # Probe level: wall time to wait for a probe's record before it is
    # flagged; servo level: how long the link may stay faulted before the
    # session ends (with its records logged), s.
    timeout_s: float = 30.0
    # Servo level, the clock: "wall" (a real robot streams its measurements
    # in wall time; the station's simulation is held to it) or "lockstep"
    # (each setpoint is answered by one step of the robot: palpate
    # robot-sim --level servo, whose Drake plant runs slower than real time
    # on a small machine).
    clock: str = "wall"
    # Servo level: a measured stream silent this long is a fault (the probe
    # under way is flagged and the robot told to hold), s; in lockstep, the
    # longest wait for a step's answer. None: 0.05 s on the wall clock, 2 s
    # in lockstep.
    stale_s: typing.Optional[float] = None  # noqa: UP045 (Drake's YAML reads Optional)

    @property
    def lcm_url(self):
        return self.lcm.lcm_url

    def with_lcm_url(self, lcm_url):
        """This configuration on another bus URL (the channel suffix kept)."""
        bus = DrakeLcmParams(
            lcm_url=lcm_url,
            channel_suffix=self.lcm.channel_suffix,
            defer_initialization=self.lcm.defer_initialization,
        )
        return dataclasses.replace(self, lcm=bus)

    def stale_limit_s(self):
        """The stale limit in force (``stale_s``, or the clock's default)."""
        if self.stale_s is not None:
            return float(self.stale_s)
        return 2.0 if self.clock == "lockstep" else 0.05

    def validate(self, label="hardware"):
        if self.level not in HARDWARE_LEVELS:
            raise ValueError(
                f"{label}.level: {self.level!r} is not one of {', '.join(HARDWARE_LEVELS)}"
            )
        if not self.timeout_s > 0:
            raise ValueError(f"{label}.timeout_s: {self.timeout_s} must be positive (s)")
        if self.stale_s is not None and not self.stale_s > 0:
            raise ValueError(f"{label}.stale_s: {self.stale_s} must be positive (s)")
        if self.clock not in SERVO_CLOCKS:
            raise ValueError(
                f"{label}.clock: {self.clock!r} is not one of {', '.join(SERVO_CLOCKS)}"
            )
        if not self.lcm.lcm_url:
            raise ValueError(f"{label}.lcm.lcm_url: give the robot's LCM bus (e.g. udpm://...)")
        return self


@dataclass
class Scenario:
    # What the scenario reproduces, in a sentence.
    description: str = ""
    # The plant: time step, contact model and approximation.
    plant_config: MultibodyPlantConfig = field(
        default_factory=lambda: MultibodyPlantConfig(
            time_step=2e-3,
            contact_model="hydroelastic_with_fallback",
            discrete_contact_approximation="lagged",
        )
    )
    probe: ProbeConfig = field(default_factory=ProbeConfig)
    organ: OrganConfig = field(default_factory=OrganConfig)
    # The true registration: the robot frame R in the organ's CAD frame C;
    # one pose, or a distribution each seed draws from (``realize_pose``).
    X_CR: Transform = field(default_factory=Transform)
    # The region of interest: a polygon in the robot frame's x-y plane, m.
    roi_xy_m: list[list[float]] = field(default_factory=list)
    # Spacing of the ground-truth grid over the ROI, m.
    ground_truth_spacing_m: float = 2e-3
    sensor: SensorConfig = field(default_factory=SensorConfig)
    # The paper's probing budget: initial design, then strategy probes.
    n_initial: int = 19
    n_probes: int = 100
    # The probing procedure: the paper's four steps, force limit, timeouts
    # (its sensor fields are copied from ``sensor`` when the station is built).
    probing: ProbingConfig = field(default_factory=ProbingConfig)
    # The estimator: strategy, GP, the CMU's schedule and depth model.
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    # How the CAD model the estimator is handed differs from the organ
    # (``models.cad``; default: it is the organ).
    cad: CadConfig = field(default_factory=CadConfig)
    # The real robot's bus and interface level (palpate run --hardware).
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    # Set by ``realize_pose``: the seed X_CR was drawn for, when it was
    # given as a distribution (not for scenario files).
    pose_seed: typing.Optional[int] = None  # noqa: UP045 (Drake's YAML reads Optional)


def _read_yaml(filename):
    """A scenario file's top-level mapping, or a ScenarioError saying what is wrong."""
    import yaml

    text = read_text_file(filename, "scenario file", ScenarioError)
    if not text.strip():
        raise ScenarioError(f"{filename} is empty: a scenario file holds a scenario's fields")
    try:
        data = yaml_load(data=text)
    except (RuntimeError, yaml.YAMLError) as err:
        raise ScenarioError(f"{filename} is not valid YAML: {str(err).splitlines()[0]}") from None
    if not isinstance(data, dict) or not data:
        raise ScenarioError(
            f"{filename}: a scenario file is a mapping: one scenario's fields "
            "(description, organ, X_CR, roi_xy_m, ...), or named scenarios of them"
        )
    return data


def is_single_scenario_file(data):
    """Whether a scenario file's mapping is one scenario (its keys are the
    Scenario's fields) rather than named scenarios."""
    return bool(set(data) & set(Scenario.__dataclass_fields__))


def scenario_specs(filename=SCENARIOS_FILE):
    """(name, spec for ``load_scenario``) of each scenario in a file, in order
    (a file of one scenario: its stem, and the file itself)."""
    data = _read_yaml(filename)
    if is_single_scenario_file(data):
        return [(os.path.splitext(os.path.basename(filename))[0], filename)]
    if filename == SCENARIOS_FILE:
        return [(name, name) for name in data]
    return [(name, f"{filename}:{name}") for name in data]


def scenario_names(filename=SCENARIOS_FILE):
    """The names of the scenarios in a file, in order (a file of one
    scenario: its stem)."""
    return [name for name, _ in scenario_specs(filename)]


def split_scenario_spec(spec):
    """(file, name) of a scenario given as NAME, FILE.yaml or FILE.yaml:NAME.

    A bare name is one of the package's scenarios (``models/scenarios.yaml``);
    a file's name is None when it is left out (its one scenario).
    """
    spec = str(spec)
    for ext in (".yaml", ".yml"):
        if ext + ":" in spec:
            path, _, name = spec.rpartition(ext + ":")
            return path + ext, name
        if spec.endswith(ext):
            return spec, None
    return SCENARIOS_FILE, spec


def load_scenario(spec):
    """A scenario given as NAME (the package's), FILE.yaml (a file of one
    scenario, or of one named scenario) or FILE.yaml:NAME.

    Relative paths in the scenario (the organ's ``mesh_file``) are relative
    to its file.

    Raises:
        ScenarioError: naming the file, the scenario or the field that is wrong.
    """
    filename, name = split_scenario_spec(spec)
    if filename == SCENARIOS_FILE:
        return LoadScenario(name)
    data = _read_yaml(filename)
    if is_single_scenario_file(data):
        if name is not None:
            raise ScenarioError(
                f"{filename} holds one scenario (its fields at the top), not named ones: "
                f"give {filename} without ':{name}'"
            )
        return LoadScenario(filename=filename)
    if name is None:
        if len(data) != 1:
            raise ScenarioError(
                f"{filename} holds {len(data)} scenarios ({', '.join(map(str, data))}): "
                f"give one as {filename}:NAME"
            )
        name = next(iter(data))
    return LoadScenario(name, filename=filename)


def LoadScenario(name=None, filename=SCENARIOS_FILE, data=None):
    """Load one scenario by name from a file of named scenarios, from a file of
    one scenario (``name`` None), or from ``data``.

    A relative ``organ.mesh_file`` is resolved against the scenario's file
    (the working directory for ``data``) and stored absolute.

    Args:
        name: A scenario's name in ``filename`` (None: ``filename`` holds
            one scenario's fields; ignored with ``data``).
        filename: The YAML file of scenarios.
        data: YAML text of one scenario (its fields; "{}" for the defaults).

    Returns:
        Scenario, validated.

    Raises:
        ScenarioError: for an unknown name (listing the valid ones), an
            unknown key, or an invalid value (naming the field).
    """
    if data is not None:
        label = "data"
    elif name is None:
        label = filename
    else:
        label = name if filename == SCENARIOS_FILE else f"{filename}:{name}"
    try:
        if data is not None:
            scenario = yaml_load_typed(schema=Scenario, data=data)
        elif name is None:
            scenario = yaml_load_typed(schema=Scenario, filename=filename)
        else:
            names = scenario_names(filename)
            if name not in names:
                raise ScenarioError(
                    f"unknown scenario {name!r}; the scenarios in {filename} are: "
                    + ", ".join(names)
                )
            scenario = yaml_load_typed(schema=Scenario, filename=filename, child_name=name)
    except RuntimeError as err:
        raise ScenarioError(f"scenario {label}: {err}") from None
    except ScenarioError:
        raise
    except (ValueError, TypeError) as err:
        # Drake's reader converts without saying where: find the field.
        raw = yaml_load(data=data) if data is not None else _read_yaml(filename)
        if isinstance(raw, dict) and name is not None:
            raw = raw.get(name, {})
        elif isinstance(raw, dict) and len(raw) == 1 and not is_single_scenario_file(raw):
            raw = next(iter(raw.values()))  # a file of one named scenario
        where = _mistyped_field(Scenario, raw)
        raise ScenarioError(
            f"scenario {label}: {where or 'a value'} is not of its type ({err}): "
            "give a number where the field is a number (SI units)"
        ) from None
    base = os.path.dirname(os.path.abspath(filename)) if data is None else os.getcwd()
    if scenario.organ.mesh_file and not os.path.isabs(scenario.organ.mesh_file):
        scenario.organ.mesh_file = os.path.normpath(os.path.join(base, scenario.organ.mesh_file))
    validate(scenario, label, base)
    return scenario


def _mistyped_field(schema, raw, prefix=""):
    """The dotted name of the first field of ``raw`` (parsed YAML) whose value
    cannot be its ``schema`` field's number type, or None."""
    if not dataclasses.is_dataclass(schema) or not isinstance(raw, dict):
        return None
    hints = typing.get_type_hints(schema)
    for key, value in raw.items():
        hint = hints.get(key)
        name = f"{prefix}{key}"
        if hint is None:
            continue
        if dataclasses.is_dataclass(hint):
            found = _mistyped_field(hint, value, name + ".")
            if found:
                return found
        elif hint in (float, int) and not _is_number(value, hint):
            return name
        elif typing.get_origin(hint) is list and isinstance(value, list):
            args = typing.get_args(hint)
            flat = np.array(value, dtype=object).ravel() if args else []
            inner = args[0] if args else None
            while typing.get_origin(inner) is list:
                inner = typing.get_args(inner)[0]
            if inner in (float, int) and not all(_is_number(v, inner) for v in flat):
                return name
    return None


def _is_number(value, kind):
    if isinstance(value, bool):
        return False
    if kind is int:
        return isinstance(value, int)
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return True


def _require(ok, label, fieldname, message):
    if not ok:
        raise ScenarioError(f"scenario {label}: {fieldname}: {message}")


def validate(scenario, label="scenario", base_dir="."):
    """Check a scenario's values (not its geometry; see ``organ_mesh``)."""
    o = scenario.organ
    _require(
        o.base_modulus_Pa > 0,
        label,
        "organ.base_modulus_Pa",
        f"{o.base_modulus_Pa} must be positive (Pa)",
    )
    _require(
        o.dissipation_s_per_m >= 0, label, "organ.dissipation_s_per_m", "must not be negative"
    )
    _require(o.max_tet_volume_m3 > 0, label, "organ.max_tet_volume_m3", "must be positive")
    _require(
        o.mesher in ("ftetwild", "tetgen"),
        label,
        "organ.mesher",
        f"{o.mesher!r} is not one of ftetwild, tetgen",
    )
    _require(
        bool(o.generator) != bool(o.mesh_file),
        label,
        "organ.generator",
        "give either a generator or a mesh_file, not both or neither (with a mesh_file, "
        'set generator: "")',
    )
    if o.generator:
        _require(
            o.generator in organs.GENERATED,
            label,
            "organ.generator",
            f"{o.generator!r} is not one of {sorted(organs.GENERATED)}",
        )
    else:
        path = o.mesh_file if os.path.isabs(o.mesh_file) else os.path.join(base_dir, o.mesh_file)
        _require(os.path.exists(path), label, "organ.mesh_file", f"{path} does not exist")
        _require(o.mesh_scale > 0, label, "organ.mesh_scale", "must be positive")
    for i, f in enumerate(o.features):
        name = f"organ.features[{i}]"
        _require(
            f.kind in FEATURE_KINDS,
            label,
            f"{name}.kind",
            f"{f.kind!r} is not one of {FEATURE_KINDS}",
        )
        _require(
            f.modulus_Pa > 0, label, f"{name}.modulus_Pa", f"{f.modulus_Pa} must be positive (Pa)"
        )
        _require(f.burial_depth_m >= 0, label, f"{name}.burial_depth_m", "must not be negative")
        if f.kind == "blob":
            _require(len(f.center_xy_m) == 2, label, f"{name}.center_xy_m", "give (x, y)")
            _require(
                len(f.semi_axes_m) == 3 and min(f.semi_axes_m) > 0,
                label,
                f"{name}.semi_axes_m",
                "give three positive semi-axes",
            )
        elif f.kind == "tube":
            _require(
                len(f.path_xy_m) >= 2,
                label,
                f"{name}.path_xy_m",
                "give at least two (x, y) points",
            )
            _require(f.radius_m > 0, label, f"{name}.radius_m", "must be positive")
        else:
            _require(
                len(f.polygon_xy_m) >= 3,
                label,
                f"{name}.polygon_xy_m",
                "give at least three (x, y) vertices",
            )
            _require(f.thickness_m > 0, label, f"{name}.thickness_m", "must be positive")
    p = scenario.probe
    _require(p.radius_m > 0, label, "probe.radius_m", "must be positive")
    _require(p.resolution_hint_m > 0, label, "probe.resolution_hint_m", "must be positive")
    s = scenario.sensor
    _require(
        s.position_noise_m >= 0 and s.force_noise_N >= 0,
        label,
        "sensor",
        "noise levels must not be negative",
    )
    _require(
        len(s.position_bias_m) == 3 and len(s.force_bias_N) == 3,
        label,
        "sensor",
        "biases are (x, y, z)",
    )
    _require(
        s.force_saturation_N > 0 and s.period_s > 0,
        label,
        "sensor",
        "force_saturation_N and period_s must be positive",
    )
    _require(
        len(scenario.roi_xy_m) >= 3 and all(len(v) == 2 for v in scenario.roi_xy_m),
        label,
        "roi_xy_m",
        "give at least three (x, y) vertices in the robot frame",
    )
    _require(
        scenario.ground_truth_spacing_m > 0, label, "ground_truth_spacing_m", "must be positive"
    )
    _require(
        scenario.n_initial >= 3 and scenario.n_probes >= 0,
        label,
        "n_initial",
        "need at least 3 initial probes and a non-negative budget",
    )
    configs = (
        (scenario.probing, "probing"),
        (scenario.estimator, "estimator"),
        (scenario.cad, "cad"),
        (scenario.hardware, "hardware"),
    )
    for config, name in configs:
        try:
            config.validate(name)
        except ValueError as err:
            raise ScenarioError(f"scenario {label}: {err}") from None
    return scenario


def X_CR(scenario):
    """The true registration as a 4x4 matrix.

    Raises:
        ScenarioError: if the scenario's X_CR is a distribution and has not
            been drawn (``realize_pose``).
    """
    if not scenario.X_CR.IsDeterministic():
        raise ScenarioError(
            "the scenario's X_CR is a distribution, not one pose: draw it for a seed "
            "with models.scenarios.realize_pose(scenario, seed)"
        )
    return scenario.X_CR.GetDeterministicValue().GetAsMatrix4()


def realize_pose(scenario, seed):
    """The scenario with its true pose drawn for ``seed`` (itself if the pose is fixed).

    A scenario may give X_CR as a distribution with Drake's stochastic
    schema, e.g. the paper's pose give or take 5 mm and 10 degrees::

        X_CR:
          translation: !UniformVector { min: [0.0, 0.005, -0.02], max: [0.01, 0.015, -0.01] }
          rotation: !Rpy { deg: !UniformVector { min: [1.5, -21.5, -4.3],
                                                 max: [21.5, -1.5, 15.7] } }

    Each seed draws its own pose (``pydrake.common.RandomGenerator(seed)``),
    the same on every machine. The drawn scenario's ``pose_seed`` is the
    seed (the ROI check then lets part of the ROI miss the organ: a drawn
    pose may move it off, and those probes find no tissue).
    """
    if scenario.X_CR.IsDeterministic():
        return scenario
    X = scenario.X_CR.Sample(RandomGenerator(int(seed)))
    return dataclasses.replace(scenario, X_CR=Transform(X), pose_seed=int(seed))


def X_WC(scenario):
    """The organ's pose in the world (robot) frame, 4x4."""
    return np.linalg.inv(X_CR(scenario))


def organ_mesh(scenario, base_dir=None):
    """The organ surface in its frame C (trimesh, m), from its generator or file."""
    o = scenario.organ
    if o.generator:
        return organs.GENERATED[o.generator]()
    base_dir = base_dir or os.path.dirname(SCENARIOS_FILE)
    path = o.mesh_file if os.path.isabs(o.mesh_file) else os.path.join(base_dir, o.mesh_file)
    return load_organ_file(path, o.mesh_scale, o.mesh_transform)


def load_organ_file(path, scale=1.0, transform=None):
    """A user's organ mesh (OBJ/STL/PLY) in the organ frame C, m."""
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as err:  # trimesh raises many types on a bad file
        raise ScenarioError(f"organ.mesh_file: {path} is not a readable mesh ({err})") from None
    mesh.apply_scale(scale)
    if transform is not None:
        mesh.apply_transform(transform.GetDeterministicValue().GetAsMatrix4())
    return mesh

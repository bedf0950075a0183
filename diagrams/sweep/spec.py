"""The sweep file: its schema (a dataclass read with ``yaml_load_typed``), its
checks, and the tasks it expands to."""

import itertools
import os
from dataclasses import dataclass, field

from diagrams.session import CHECKPOINTS, IOU_TARGET
from systems.estimation.constants import (
    DEFORMATIONS,
    FIDELITIES,
    GP_MODELS,
    STRATEGY_NAMES,
    default_gp_model,
)

DATASET_INITIAL = 19  # the paper's initial design, also on recorded data
DATASET_PROBES = 119
# More seeds than this in one sweep is a typing error, not a plan.
MAX_SEEDS = 10_000


class SweepError(ValueError):
    """A sweep file or results folder that cannot be used; says what to fix."""


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep.

    Attributes:
        kind: "scenario" (a simulated session) or "dataset" (a replay).
        target: The scenario (a name, ``FILE.yaml`` or ``FILE.yaml:NAME``),
            or the dataset's name or path.
        strategy, seed: The strategy and its seed.
        fidelity: "dynamic" or "quasistatic"; "replay" for a dataset.
        probes: All probes, the initial design included (None: the
            scenario's own budget).
        deformation: The CMU's depth model.
        gp: The GP model (``constants.GP_MODELS``): "fixed" (the paper's),
            "ml", "log" or "log_ml"; "default" (the default) is the
            strategy's own (``constants.default_gp_model``: log for lse and
            joint, fixed for the others) and is stored as that name.
    """

    kind: str
    target: str
    strategy: str
    seed: int
    fidelity: str
    probes: int | None
    deformation: str = "affine"
    gp: str = "default"

    def __post_init__(self):
        if self.gp == "default":
            object.__setattr__(self, "gp", default_gp_model(self.strategy))

    @property
    def task_id(self):
        """A name unique in the sweep, also its run folder's."""
        path, _, name = self.target.partition(".yaml:")
        stem = os.path.splitext(os.path.basename(path))[0] or path
        target = f"{stem}-{name}" if name else stem
        budget = "default" if self.probes is None else str(self.probes)
        # The strategy's own GP keeps the id without a suffix (for the
        # paper's strategies, the ids of a results file from before the axis).
        gp = "" if self.gp == default_gp_model(self.strategy) else f"__gp{self.gp}"
        return (
            f"{target}__{self.fidelity}__{self.strategy}{gp}__p{budget}__{self.deformation}"
            f"__s{self.seed}"
        )


@dataclass
class Sweep:
    """A sweep file (see ``diagrams.sweep``): every field as a list, after the
    file's scalar shorthands (``seeds: 20``, ``fidelity: quasistatic``,
    ``probes: 119``) are expanded."""

    # The sweep's name: the report's title and the default output folder's.
    name: str = "sweep"
    # Scenarios: names (``palpate scenarios``), FILE.yaml or FILE.yaml:NAME.
    scenarios: list[str] = field(default_factory=list)
    # Recorded datasets, replayed: names in the shared data folder, or paths.
    datasets: list[str] = field(default_factory=list)
    # Strategies (systems.estimation.constants.STRATEGY_NAMES).
    strategies: list[str] = field(default_factory=list)
    # The GP models, each strategy run with each: default (each strategy's
    # own, what palpate run uses: log for lse and joint, fixed for the
    # others), fixed (the paper's), ml (maximum likelihood on a schedule),
    # log and log_ml (the same on log stiffness).
    gp: list[str] = field(default_factory=lambda: ["default"])
    # Seeds of the strategy's choices and the sensor noise (the file may
    # give a count N for 0 .. N-1).
    seeds: list[int] = field(default_factory=list)
    # Fidelities of the simulated sessions.
    fidelity: list[str] = field(default_factory=lambda: ["quasistatic"])
    # Probe budgets, the initial design included (empty: each scenario's
    # own; a dataset's 119).
    probes: list[int] = field(default_factory=list)
    # Strategy probes after the design at which the map is scored.
    checkpoints: list[int] = field(default_factory=lambda: list(CHECKPOINTS))
    # The IoU the probes are counted to.
    iou_target: float = IOU_TARGET
    # The CMU's depth model.
    deformation: str = "affine"

    @property
    def fidelities(self):
        return self.fidelity

    def tasks(self):
        """Every combination, in a fixed order (the table's)."""
        budgets = self.probes or [None]
        grid = list(itertools.product(budgets, self.strategies, self.gp, self.seeds))
        tasks = [
            SweepTask("scenario", target, strategy, seed, fidelity, probes, self.deformation, gp)
            for target, fidelity in itertools.product(self.scenarios, self.fidelity)
            for probes, strategy, gp, seed in grid
        ]
        tasks += [
            SweepTask(
                "dataset",
                target,
                strategy,
                seed,
                "replay",
                DATASET_PROBES if probes is None else probes,
                self.deformation,
                gp,
            )
            for target in self.datasets
            for probes, strategy, gp, seed in grid
        ]
        return tasks

    def columns(self):
        """The results file's columns."""
        from diagrams.sweep.results import result_columns

        return result_columns(self.checkpoints, self.iou_target)


FIELDS = tuple(Sweep.__dataclass_fields__)


def load_sweep(path):
    """Read and check a sweep file.

    Raises:
        SweepError: naming the file and the field that is wrong, before
            anything runs.
    """
    import yaml

    from systems.estimation.textfile import read_text_file

    text = read_text_file(path, "sweep file", SweepError)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise SweepError(f"{path} is not valid YAML: {err}") from err
    return parse_sweep(data, source=path)


def parse_sweep(data, source="sweep"):
    """A ``Sweep`` from the sweep file's mapping (see ``load_sweep``).

    The shorthands are expanded and each field's type checked (an error
    names the field), the mapping is read into ``Sweep`` with
    ``yaml_load_typed``, then the values are checked.
    """
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    def fail(name, why):
        raise SweepError(f"{source}: field '{name}': {why}")

    if not isinstance(data, dict):
        raise SweepError(
            f"{source}: a sweep file is a mapping of fields ({', '.join(FIELDS)}), "
            f"not {type(data).__name__}"
        )
    unknown = sorted(set(data) - set(FIELDS), key=str)
    if unknown:
        fail(unknown[0], f"not a sweep field; the fields are {', '.join(FIELDS)}")

    def names(key, choices=None, required=False):
        value = data.get(key)
        if value is None:
            if required:
                fail(key, "missing: give a list")
            return []
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            fail(key, f"must be a list of names, not {value!r}")
        if len(set(value)) != len(value):
            fail(key, f"names a value twice: {value}")
        for v in value:
            if choices is not None and v not in choices:
                fail(key, f"{v!r} is not one of {', '.join(choices)}")
        return value

    def integer(key, value, minimum):
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            fail(key, f"{value!r} is not an integer of at least {minimum}")
        return value

    expanded = {
        "scenarios": names("scenarios"),
        "datasets": names("datasets"),
        "strategies": names("strategies", STRATEGY_NAMES, required=True),
        "fidelity": names("fidelity", FIDELITIES) or ["quasistatic"],
        "gp": names("gp", [*GP_MODELS, "default"]) or ["default"],
    }
    if not expanded["scenarios"] and not expanded["datasets"]:
        fail("scenarios", "the sweep names no scenario and no dataset: give one or both")

    seeds = data.get("seeds")
    if seeds is None:
        fail("seeds", "missing: give a count (20 means 0..19) or a list of seeds")
    if isinstance(seeds, list):
        seeds = [integer("seeds", s, 0) for s in seeds]
        if not seeds or len(set(seeds)) != len(seeds):
            fail("seeds", f"must be distinct and at least one: {seeds}")
    else:
        count = integer("seeds", seeds, 1)
        if count > MAX_SEEDS:
            fail("seeds", f"{count} seeds: at most {MAX_SEEDS} in one sweep")
        seeds = list(range(count))
    expanded["seeds"] = seeds

    probes = data.get("probes")
    if probes is None:
        probes = []
    elif isinstance(probes, list):
        probes = [integer("probes", p, 1) for p in probes]
    else:
        probes = [integer("probes", probes, 1)]
    if expanded["datasets"] and any(p <= DATASET_INITIAL for p in probes):
        fail("probes", f"a replay needs more than the {DATASET_INITIAL}-probe design: {probes}")
    expanded["probes"] = probes

    checkpoints = data.get("checkpoints", list(CHECKPOINTS))
    if not isinstance(checkpoints, list) or not checkpoints:
        fail("checkpoints", f"must be a list of probe counts, not {checkpoints!r}")
    checkpoints = [integer("checkpoints", c, 1) for c in checkpoints]
    if sorted(set(checkpoints)) != checkpoints:
        fail("checkpoints", f"must rise with no repeat: {checkpoints}")
    expanded["checkpoints"] = checkpoints

    iou_target = data.get("iou_target", IOU_TARGET)
    if isinstance(iou_target, bool) or not isinstance(iou_target, int | float):
        fail("iou_target", f"must be a number in (0, 1], not {iou_target!r}")
    if not 0 < iou_target <= 1:
        fail("iou_target", f"must be in (0, 1], not {iou_target}")
    expanded["iou_target"] = float(iou_target)

    deformation = data.get("deformation", "affine")
    if deformation not in DEFORMATIONS:
        fail("deformation", f"{deformation!r} is not one of {', '.join(DEFORMATIONS)}")
    expanded["deformation"] = deformation
    name = data.get("name", os.path.splitext(os.path.basename(str(source)))[0])
    if not isinstance(name, str) or not name:
        fail("name", f"must be a non-empty string, not {name!r}")
    if name in (".", "..") or os.sep in name or "/" in name:
        fail(
            "name", f"{name!r} names a folder, not a sweep: give a plain name such as 'strategies'"
        )
    expanded["name"] = name
    try:
        return yaml_load_typed(schema=Sweep, data=yaml.safe_dump(expanded))
    except RuntimeError as err:  # the checks above should leave nothing for it
        raise SweepError(f"{source}: {err}") from None

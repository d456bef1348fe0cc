"""A robot as one YAML file beside its URDF: the file *is* the robot description.

Read by the generic ``robot=urdf`` plugin (``robot=urdf robot.description=my_robot.yaml``)
and by the plugin manager for packages that ship robots without Python (entry-point group
:data:`ROBOT_ENTRY_POINTS`: ``my_robot = "my_robot_package"`` registers the package's
``my_robot.yaml`` as ``+robot=my_robot``). Paths in the file are relative to the file.

The keys (``docs/robot_plugins.md`` has a complete example)::

    name: my_robot                 # the option's name (the file's stem by default)
    summary: one line for retarget-plugins
    urdf: my_robot.urdf
    package_dirs: [meshes]         # where package:// mesh URIs resolve (default: the URDF's)
    arms:                          # per side: the arm joints and the four named frames
      left: {joints: [...], shoulder_frame: ..., elbow_frame: ..., wrist_frame: ...,
             palm_frame: ..., collision_links: [...]}
      right: {...}
    hands:                         # per side: the command channels; presets/substitutes/
      left: {channels: [...]}      # reference_state per hand override the shared ones
      right: {channels: [...]}
    presets: {open: [...], fist: [...], ...}   # handshape -> channel values [rad]
    substitutes: {three: two}      # state the hand cannot form -> preset used instead
    reference_state: open
    reference: {joint: angle}      # arm joints of the reference pose [rad] (others 0)
    locked: {joint: angle}         # joints held fixed [rad]
    velocity_limits: {joint: limit}      # [rad/s], overriding the URDF's
    acceleration_limits: {joint: limit}  # [rad/s²]
    mujoco_compatible: true
    notes: [facts every run's report states]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import MISSING

from retarget_framework.errors import RobotDescriptionError
from retarget_framework.robot import Robot, RobotDescription, build_description
from retarget_framework.types import SIDES

ROBOT_ENTRY_POINTS = "retarget_framework.robots"  # packages whose <name>.yaml is a robot
REQUIRED_KEYS = ("urdf", "arms", "hands")
OPTIONAL_KEYS = (
    "name",
    "summary",
    "package_dirs",
    "presets",
    "substitutes",
    "reference_state",
    "reference",
    "locked",
    "velocity_limits",
    "acceleration_limits",
    "mujoco_compatible",
    "notes",
)
ARM_KEYS = ("joints", "shoulder_frame", "elbow_frame", "wrist_frame", "palm_frame")
HAND_KEYS = ("channels",)


def load_yaml(path: Path) -> dict[str, Any]:
    """The mapping a robot file holds (YAML, safe loader), or a clear error naming it."""
    import yaml

    path = Path(path)
    try:
        loaded = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RobotDescriptionError(f"robot file {path}: cannot read it ({exc.strerror})") from exc
    except yaml.YAMLError as exc:
        raise RobotDescriptionError(f"robot file {path} is not valid YAML: {exc}") from exc
    if not isinstance(loaded, dict):
        raise RobotDescriptionError(f"robot file {path} must hold a mapping of keys")
    return loaded


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise RobotDescriptionError(f"{where} must be a mapping, got {type(value).__name__}")
    return {str(k): v for k, v in value.items()}


def _per_side(value: Any, where: str, required: tuple[str, ...]) -> list[dict[str, Any]]:
    sides = _mapping(value, where)
    if sorted(sides) != sorted(SIDES):
        raise RobotDescriptionError(
            f"{where} needs exactly the sides {list(SIDES)}, got {sorted(sides)}"
        )
    out = []
    for side in SIDES:
        spec = _mapping(sides[side], f"{where}.{side}")
        missing = [k for k in required if k not in spec]
        if missing:
            raise RobotDescriptionError(f"{where}.{side} needs {missing}")
        out.append(spec)
    return out


def _floats(value: Any, where: str) -> dict[str, float]:
    out = {}
    for key, v in _mapping(value, where).items():
        try:
            out[key] = float(v)
        except (TypeError, ValueError):
            raise RobotDescriptionError(f"{where}.{key} must be a number, got {v!r}") from None
    return out


def description_from_mapping(spec: Mapping[str, Any], source: Path) -> RobotDescription:
    """The :class:`RobotDescription` a robot file's mapping describes; ``source`` is the
    file (paths are relative to its folder, errors name it)."""
    source = Path(source)
    where = str(source)
    unknown = sorted(set(spec) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise RobotDescriptionError(
            f"robot file {where}: unknown keys {unknown}; valid: "
            f"{', '.join([*REQUIRED_KEYS, *OPTIONAL_KEYS])}"
        )
    missing = [k for k in REQUIRED_KEYS if spec.get(k) is None]
    if missing:
        raise RobotDescriptionError(f"robot file {where}: needs {missing}")
    folder = source.parent

    def path(value: Any) -> Path:
        p = Path(str(value)).expanduser()
        return p if p.is_absolute() else folder / p

    urdf = path(spec["urdf"])
    arms = _per_side(spec["arms"], f"{where}: arms", ARM_KEYS)
    hands = _per_side(spec["hands"], f"{where}: hands", HAND_KEYS)
    shared = {
        "presets": _mapping(spec.get("presets"), f"{where}: presets"),
        "substitutes": _mapping(spec.get("substitutes"), f"{where}: substitutes"),
        "reference_state": spec.get("reference_state", "open"),
    }
    hand_specs = []
    for side, hand in zip(SIDES, hands, strict=True):
        merged = {**shared, **hand}
        if not merged["presets"]:
            raise RobotDescriptionError(
                f"robot file {where}: the {side} hand has no presets (give `presets` for both "
                f"hands or `hands.{side}.presets`)"
            )
        hand_specs.append(merged)
    package_dirs = spec.get("package_dirs")
    return build_description(
        name=str(spec.get("name") or source.stem),
        urdf_path=urdf,
        arms=arms,
        hands=hand_specs,
        reference=_floats(spec.get("reference"), f"{where}: reference"),
        locked=_floats(spec.get("locked"), f"{where}: locked"),
        package_dirs=(
            [path(p) for p in package_dirs] if package_dirs is not None else [urdf.parent]
        ),
        notes=[str(n) for n in spec.get("notes") or ()],
        velocity_limits=_floats(spec.get("velocity_limits"), f"{where}: velocity_limits"),
        acceleration_limits=_floats(
            spec.get("acceleration_limits"), f"{where}: acceleration_limits"
        ),
        mujoco_compatible=bool(spec.get("mujoco_compatible", True)),
    )


def description_from_file(path: Path) -> RobotDescription:
    """The robot a YAML file describes (see the module docstring)."""
    return description_from_mapping(load_yaml(path), Path(path))


# The description's mappings: an override on the command line adds to (or replaces keys
# of) the file's; every other key replaces the file's value when set.
MERGED_KEYS = (
    "presets",
    "substitutes",
    "reference",
    "locked",
    "velocity_limits",
    "acceleration_limits",
)


@dataclass
class UrdfRobotConfig:
    """``robot=urdf``: a robot described by a YAML file (``robot.description=<file>``) and/or
    by these fields, which are the file's keys (module docstring). Mapping fields add to the
    file's (``robot.reference.left_elbow_joint=0.3``); the others replace its value when set.
    """

    _target_: str = "retarget_framework.robot_yaml.UrdfRobot"
    # The robot's YAML file (required; null describes the robot with the fields alone).
    description: str | None = MISSING
    name: str | None = None
    summary: str | None = None
    urdf: str | None = None
    package_dirs: list[str] | None = None
    arms: Any = None
    hands: Any = None
    presets: dict[str, list[float]] = field(default_factory=dict)
    substitutes: dict[str, str] = field(default_factory=dict)
    reference_state: str | None = None
    reference: dict[str, float] = field(default_factory=dict)
    locked: dict[str, float] = field(default_factory=dict)
    velocity_limits: dict[str, float] = field(default_factory=dict)
    acceleration_limits: dict[str, float] = field(default_factory=dict)
    mujoco_compatible: bool | None = None
    notes: list[str] | None = None


def _plain(value: Any) -> Any:
    """OmegaConf containers -> plain dicts and lists (Hydra passes DictConfig/ListConfig)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple) or type(value).__name__ == "ListConfig":
        return [_plain(v) for v in value]
    return value


class UrdfRobot(Robot):
    """A robot whose description is data: a YAML file and/or the config's fields
    (:class:`UrdfRobotConfig`); read and checked when it is built, so a bad file is refused
    before any input is read."""

    def __init__(self, description: str | None = None, **fields: Any) -> None:
        if description is not None:
            source = Path(str(description)).expanduser().absolute()
            if not source.is_file():
                raise RobotDescriptionError(
                    f"robot.description={description}: no such file (give the robot's YAML "
                    "file; docs/robot_plugins.md shows one)"
                )
            spec = load_yaml(source)
        else:
            source, spec = Path.cwd() / "robot.yaml", {}
        for key, value in _plain(fields).items():
            if key in MERGED_KEYS:
                if value:
                    spec[key] = {**_mapping(spec.get(key), f"{source}: {key}"), **value}
            elif value is not None:
                spec[key] = value
        self.source = source
        self.summary = str(spec.get("summary") or "")
        self._description = description_from_mapping(spec, source)

    def description(self) -> RobotDescription:
        return self._description

    def __repr__(self) -> str:
        return f"UrdfRobot({self._description.name!r} from {self.source})"

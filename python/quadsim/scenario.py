"""The parts of a quadsim scenario file (TOML) a Python controller needs, with the paper's
defaults (scenarios/paper.toml lists every key; shared-types/src/config is the schema).

The Rust processes of the run validate the whole file; this module reads only the keys below
and refuses a wrong type or a value out of range, naming the key and what is valid.
"""

import math
import tomllib

#: [vehicle] defaults: Table 1 of the paper (shared-types/src/config/vehicle.rs).
VEHICLE_DEFAULTS = {
    "mass": 1.1,
    "arm_length": 0.223,
    "jx": 6.825e-3,
    "jy": 6.825e-3,
    "jz": 12.39e-3,
    "jp": 6e-5,
    "gravity": 9.81,
    "thrust_coefficient": 1e-5,
    "drag_coefficient": 1.1e-6,
}
#: The other keys read here, with their defaults (section, key) -> value.
OTHER_DEFAULTS = {
    ("planner", "lead_ticks"): 500,
    ("plant", "dt"): 0.001,
    ("run", "duration"): 40.0,
    ("fleet", "vehicles"): 1,
    ("fleet", "layout"): "grid",
    ("fleet", "columns"): 32,
    ("fleet", "spacing"): [1.5, 1.5],
    ("fleet", "points"): [],
}
MAX_VEHICLES = 4096


class ScenarioError(ValueError):
    """A scenario file that cannot be used, with the file and the key named."""


class Vehicle:
    """One vehicle's physical parameters ([vehicle], SI units), with the lane offset of the
    fleet's layout (m) that the runtime adds to the shared reference."""

    __slots__ = tuple(VEHICLE_DEFAULTS) + ("index", "offset", "rotor_force_min", "rotor_force_max")

    def __init__(self, values, index=0, offset=(0.0, 0.0, 0.0), rotor_limits=(None, None)):
        for k, v in values.items():
            setattr(self, k, v)
        self.index = index
        self.offset = tuple(offset)
        self.rotor_force_min, self.rotor_force_max = rotor_limits

    @property
    def yaw_moment_ratio(self):
        """c of eq. (3): yaw moment per unit rotor force, m (d / b, errata E7)."""
        return self.drag_coefficient / self.thrust_coefficient

    @property
    def inertia(self):
        return (self.jx, self.jy, self.jz)

    def __repr__(self):
        return "Vehicle(" + ", ".join(f"{k}={getattr(self, k)!r}" for k in self.__slots__) + ")"


def _number(origin, key, value, check, what):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{origin}: {key} = {value!r} is invalid: must be a number ({what})")
    v = float(value)
    if not math.isfinite(v) or not check(v):
        raise ScenarioError(f"{origin}: {key} = {value!r} is invalid: must be {what}")
    return v


class Scenario:
    """The keys of a scenario a controller uses. ``path`` None: the paper's scenario."""

    def __init__(self, path=None, duration=None, vehicles=None, estimator=False):
        self.path = path
        origin = str(path) if path else "the paper's scenario"
        data = {}
        if path is not None:
            try:
                with open(path, "rb") as f:
                    data = tomllib.load(f)
            except FileNotFoundError:
                raise ScenarioError(f"scenario file {path}: no such file") from None
            except tomllib.TOMLDecodeError as e:
                raise ScenarioError(f"scenario file {path}: {e}") from None
            except OSError as e:
                raise ScenarioError(f"scenario file {path}: {e.strerror}") from None
        self.origin = origin
        self.data = data

        def get(section, key, default):
            sec = data.get(section, {})
            if not isinstance(sec, dict):
                raise ScenarioError(f"{origin}: [{section}] must be a table, found {sec!r}")
            return sec.get(key, default)

        vehicle = {}
        for key, default in VEHICLE_DEFAULTS.items():
            check = (lambda v: v >= 0) if key == "jp" else (lambda v: v > 0)
            what = "a finite number >= 0" if key == "jp" else "a finite number > 0"
            vehicle[key] = _number(origin, f"vehicle.{key}", get("vehicle", key, default), check, what)
        self.vehicle = vehicle
        self.rotor_limits = tuple(
            None if get("plant", k, None) is None
            else _number(origin, f"plant.{k}", get("plant", k, None), lambda v: True, "a finite number")
            for k in ("rotor_force_min", "rotor_force_max")
        )
        lead = get("planner", "lead_ticks", OTHER_DEFAULTS[("planner", "lead_ticks")])
        if isinstance(lead, bool) or not isinstance(lead, int) or not 1 <= lead <= 1000:
            raise ScenarioError(f"{origin}: planner.lead_ticks = {lead!r} is invalid: must be a whole number in 1..=1000")
        self.lead_ticks = lead
        self.dt = _number(origin, "plant.dt", get("plant", "dt", 0.001), lambda v: v > 0, "a finite number > 0")
        self.duration = _number(origin, "run.duration", get("run", "duration", 40.0), lambda v: v > 0, "a finite number > 0")
        if duration is not None:
            self.duration = _number("--duration", "--duration", duration, lambda v: v > 0, "a finite number of seconds > 0")
        n = get("fleet", "vehicles", 1) if vehicles is None else vehicles
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_VEHICLES:
            where = "--vehicles" if vehicles is not None else f"{origin}: fleet.vehicles"
            raise ScenarioError(f"{where} = {n!r} is invalid: must be a whole number in 1..={MAX_VEHICLES}")
        self.vehicles = n
        self.offsets = self._offsets(get, origin)
        self.sweeps = get("fleet", "sweep", [])
        # What the controller flies on (the Rust processes validate the rest of both tables).
        sensors = get("sensors", "enabled", False) is True
        enabled = get("estimator", "enabled", False) is True
        fed = get("estimator", "controller_input", "truth")
        if fed not in ("truth", "estimate"):
            raise ScenarioError(f"{origin}: estimator.controller_input = {fed!r} is invalid: must be \"truth\" or \"estimate\"")
        if estimator:
            if not sensors:
                raise ScenarioError("--estimator = true is invalid: needs sensors.enabled = true: add [sensors] enabled = true "
                                    "to the scenario, or use scenarios/mocap.toml or scenarios/gnss.toml")
            enabled, fed = True, "estimate"
        self.flies_on_estimate = enabled and fed == "estimate"

    def _offsets(self, get, origin):
        n = self.vehicles
        layout = get("fleet", "layout", "grid")
        if layout == "points":
            points = get("fleet", "points", [])
            if not isinstance(points, list) or len(points) != n:
                raise ScenarioError(f"{origin}: fleet.points has {len(points) if isinstance(points, list) else points!r} entries: layout \"points\" needs exactly {n} (one per vehicle)")
            out = []
            for i, p in enumerate(points):
                if not isinstance(p, list) or len(p) != 3:
                    raise ScenarioError(f"{origin}: fleet.points[{i}] = {p!r} is invalid: must be [dx, dy, dz]")
                out.append(tuple(_number(origin, f"fleet.points[{i}]", x, lambda v: True, "a finite number") for x in p))
            return out
        if layout != "grid":
            raise ScenarioError(f"{origin}: fleet.layout = {layout!r} is invalid: must be \"grid\" or \"points\"")
        columns = get("fleet", "columns", 32)
        if isinstance(columns, bool) or not isinstance(columns, int) or columns < 1:
            raise ScenarioError(f"{origin}: fleet.columns = {columns!r} is invalid: must be a whole number >= 1")
        spacing = get("fleet", "spacing", [1.5, 1.5])
        if not isinstance(spacing, list) or len(spacing) != 2:
            raise ScenarioError(f"{origin}: fleet.spacing = {spacing!r} is invalid: must be [dy, dz]")
        dy, dz = (_number(origin, "fleet.spacing", s, lambda v: True, "a finite number") for s in spacing)
        return [(0.0, (i % columns) * dy, (i // columns) * dz) for i in range(n)]

    def vehicle_params(self, i):
        """Vehicle i's parameters: [vehicle] with the fleet's sweeps of vehicle.* keys applied
        (values = [...] or from/to, as shared-types/src/config/fleet.rs), and its lane offset."""
        values = dict(self.vehicle)
        n = self.vehicles
        for j, sweep in enumerate(self.sweeps):
            key = sweep.get("key", "") if isinstance(sweep, dict) else ""
            if not key.startswith("vehicle."):
                continue  # controller.* keys are the Rust controller's; plant.* the plant's
            name = key[len("vehicle."):]
            if name not in values:
                raise ScenarioError(f"{self.origin}: fleet.sweep[{j}].key = {key!r} is not a key of [vehicle] (valid: {', '.join(VEHICLE_DEFAULTS)})")
            if "values" in sweep:
                vals = sweep["values"]
                if not isinstance(vals, list) or len(vals) != n:
                    raise ScenarioError(f"{self.origin}: fleet.sweep[{j}].values needs exactly {n} values (one per vehicle)")
                v = vals[i]
            else:
                lo, hi = sweep.get("from"), sweep.get("to")
                v = lo if n == 1 else lo + (hi - lo) * i / (n - 1)
            values[name] = _number(self.origin, f"fleet.sweep[{j}] ({key}) for vehicle {i}", v, lambda x: x > 0 or name == "jp", "a finite number > 0")
        return Vehicle(values, i, self.offsets[i], self.rotor_limits)

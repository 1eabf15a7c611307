"""A sweep specification (YAML) and the trials it expands to.

A spec names scenes, methods, seeds and the parameter sets to try::

    name: blocks                       # optional, used in titles
    scenes: [panda_block, ur5_block]   # names (config/scenes) or YAML files
    methods: [sampled_cbf, linearized_sdf]
    seeds: {start: 0, count: 10}       # or a list [0, 1, 5]
    robot: {urdf: ..., srdf: ..., package_path: [...], collision_geometry: hull}
    trial: {time_limit: 8.0, start_perturbation: 0.05, obstacle_perturbation: 0.005,
            check_rate: 1000.0}
    filter: {verify_rounds: 2}         # FilterConfig fields fixed for every set
    follower: {velocity_scale: 0.5}    # FollowerConfig fields (replan: true|false)
    grid:                              # every combination of these values ...
      kappa: [50.0, 100.0]
      follower.velocity_scale: [0.3, 0.5]
    random:                            # ... and/or random draws (seeded)
      count: 4
      seed: 0
      fields:
        margin: {uniform: [0.002, 0.006]}
        kappa: {log_uniform: [20.0, 200.0]}
        verify_rounds: {integers: [0, 3]}
        structure: {choice: [aligned, diagonal]}

A parameter set is one point of the grid (or one draw): FilterConfig fields
by name, follower fields as ``follower.<field>``. With neither ``grid`` nor
``random`` there is one set, the fixed values. Every trial is one (scene,
method, parameter set, seed); its *key* is its full configuration, see
:func:`trial_key`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cbf_filter.core.paths import scene_path, share_dir
from cbf_filter.core.methods.config import METHODS
from cbf_filter.core.filter.safety_filter import FilterConfig
from cbf_filter.planner.follower import FollowerConfig
from cbf_filter.planner.replan import ReplanConfig

from ..bench import SCENE_FILTER_DEFAULTS

_FILTER_FIELDS = {f.name for f in fields(FilterConfig)} - {"method", "seed"}
_FOLLOWER_FIELDS = {f.name for f in fields(FollowerConfig)}  # 'replan' is a bool here
_TRIAL_DEFAULTS = {"start_perturbation": 0.05, "obstacle_perturbation": 0.005,
                   "check_rate": 1000.0, "time_limit": None}
_ROBOT_DEFAULTS = {"urdf": None, "srdf": None, "package_path": [], "collision_geometry": "hull"}
_TOP = {"name", "scenes", "methods", "seeds", "robot", "trial", "filter", "follower", "grid",
        "random"}


class SpecError(ValueError):
    """A bad sweep spec, in one line naming the file and the field."""


@dataclass(frozen=True)
class Sweep:
    """A parsed spec: what to run, before the expansion into trials."""

    name: str
    source: str
    scenes: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    robot: dict
    trial: dict
    filter: dict
    follower: dict
    param_sets: tuple[dict, ...]  # each: {"kappa": 50.0, "follower.velocity_scale": 0.3, ...}

    def trials(self) -> list[dict]:
        """Every trial key, in a stable order (scene, method, set, seed)."""
        return [trial_key(self, sc, m, ps, s) for sc in self.scenes for m in self.methods
                for ps in self.param_sets for s in self.seeds]


def _err(src: str, field: str, why: str) -> SpecError:
    return SpecError(f"{src}: {field}: {why}")


def _check_value(src: str, field: str, name: str, value: Any) -> Any:
    """``value`` for FilterConfig/FollowerConfig field ``name``, typed like its default."""
    if name.startswith("follower."):
        sub = name.split(".", 1)[1]
        if sub not in _FOLLOWER_FIELDS:
            raise _err(src, field, f"unknown follower field '{sub}' "
                       f"(one of {', '.join(sorted(_FOLLOWER_FIELDS))})")
        default: Any = False if sub == "replan" else getattr(FollowerConfig(), sub)
    elif name in _FILTER_FIELDS:
        default = getattr(FilterConfig(), name)
    else:
        raise _err(src, field, f"unknown field '{name}' (a FilterConfig field, or "
                   "follower.<field>; method and seed have their own entries)")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise _err(src, field, f"expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise _err(src, field, f"expected an integer, got {value!r}")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _err(src, field, f"expected a finite number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise _err(src, field, f"expected a string, got {value!r}")
    return value


def _grid(src: str, grid: Any) -> list[dict]:
    if not isinstance(grid, dict) or not grid:
        raise _err(src, "grid", "expected a mapping of field: [values]")
    names, values = [], []
    for name, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise _err(src, f"grid.{name}", "expected a non-empty list of values")
        names.append(str(name))
        values.append([_check_value(src, f"grid.{name}", str(name), v) for v in vals])
    return [dict(zip(names, combo)) for combo in itertools.product(*values)]


def _draw(src: str, field: str, name: str, rule: Any, rng: np.random.Generator) -> Any:
    """One random value by ``rule`` ({uniform|log_uniform|integers: [lo, hi]} or {choice: [...]})."""
    if not isinstance(rule, dict) or len(rule) != 1:
        raise _err(src, field, "expected one of {uniform: [lo, hi]}, {log_uniform: [lo, hi]}, "
                   "{integers: [lo, hi]}, {choice: [values]}")
    kind, arg = next(iter(rule.items()))
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise _err(src, field, "choice: expected a non-empty list")
        return _check_value(src, field, name, arg[int(rng.integers(len(arg)))])
    if (kind not in ("uniform", "log_uniform", "integers") or not isinstance(arg, list)
            or len(arg) != 2 or not all(isinstance(a, (int, float)) for a in arg) or arg[0] > arg[1]):
        raise _err(src, field, f"{kind}: expected [lo, hi] with lo <= hi")
    lo, hi = float(arg[0]), float(arg[1])
    if kind == "integers":
        return _check_value(src, field, name, int(rng.integers(int(lo), int(hi) + 1)))
    if kind == "log_uniform":
        if lo <= 0:
            raise _err(src, field, "log_uniform: bounds must be > 0")
        return _check_value(src, field, name, float(math.exp(rng.uniform(math.log(lo), math.log(hi)))))
    return _check_value(src, field, name, float(rng.uniform(lo, hi)))


def _random(src: str, spec: Any) -> list[dict]:
    if not isinstance(spec, dict) or not isinstance(spec.get("fields"), dict) or not spec["fields"]:
        raise _err(src, "random", "expected {count: K, seed: S, fields: {field: rule}}")
    count, seed = spec.get("count", 1), spec.get("seed", 0)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise _err(src, "random.count", f"expected a positive integer, got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _err(src, "random.seed", f"expected an integer, got {seed!r}")
    rng = np.random.default_rng(seed)
    return [{str(n): _draw(src, f"random.fields.{n}", str(n), r, rng)
             for n, r in spec["fields"].items()} for _ in range(count)]


def _seeds(src: str, seeds: Any) -> tuple[int, ...]:
    if isinstance(seeds, dict):
        start, count = seeds.get("start", 0), seeds.get("count")
        if (isinstance(start, bool) or not isinstance(start, int) or isinstance(count, bool)
                or not isinstance(count, int) or count < 1 or set(seeds) - {"start", "count"}):
            raise _err(src, "seeds", "expected {start: S, count: K} with K >= 1")
        return tuple(range(start, start + count))
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise _err(src, "seeds", "expected {start: S, count: K} or a list of integers >= 0")
    return tuple(dict.fromkeys(seeds))


def _section(src: str, d: dict, name: str, defaults: dict | None) -> dict:
    sec = d.get(name) or {}
    if not isinstance(sec, dict):
        raise _err(src, name, "expected a mapping")
    if defaults is None:  # filter / follower: typed like the dataclass fields
        prefix = "follower." if name == "follower" else ""
        return {k: _check_value(src, f"{name}.{k}", prefix + str(k), v) for k, v in sec.items()}
    bad = set(sec) - set(defaults)
    if bad:
        raise _err(src, f"{name}.{sorted(bad)[0]}", f"unknown field (one of {', '.join(defaults)})")
    return {**defaults, **sec}


def _names(src: str, d: dict, name: str, allowed: tuple[str, ...] | None) -> tuple[str, ...]:
    v = d.get(name)
    v = [v] if isinstance(v, str) else v
    if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
        raise _err(src, name, "expected a name or a non-empty list of names")
    if allowed is not None:
        bad = [x for x in v if x not in allowed]
        if bad:
            raise _err(src, name, f"unknown method '{bad[0]}' ({', '.join(allowed)})")
    return tuple(dict.fromkeys(v))


def parse_spec(d: Any, source: str = "<spec>") -> Sweep:
    """A :class:`Sweep` from a spec mapping; :class:`SpecError` names the bad field."""
    if not isinstance(d, dict):
        raise SpecError(f"{source}: expected a mapping at the top level")
    bad = set(d) - _TOP
    if bad:
        raise _err(source, sorted(bad)[0], f"unknown entry (one of {', '.join(sorted(_TOP))})")
    base = Path(source).parent if source not in ("<spec>", "<dict>") else Path(".")
    scenes = []
    for sc in _names(source, d, "scenes", None):
        p = scene_path(sc)
        named = p != Path(sc)  # a name in config/scenes, not a file
        if not named and not p.is_absolute() and not p.is_file():
            p = base / p  # a scene file named relative to the spec
        if not p.is_file():
            raise _err(source, "scenes", f"no scene '{sc}' (not a name in config/scenes nor a file)")
        scenes.append(sc if named else str(p.resolve()))
    sets: list[dict] = []
    if d.get("grid") is not None:
        sets += _grid(source, d["grid"])
    if d.get("random") is not None:
        sets += _random(source, d["random"])
    robot = _section(source, d, "robot", _ROBOT_DEFAULTS)
    if robot["collision_geometry"] not in ("hull", "mesh"):
        raise _err(source, "robot.collision_geometry", "expected hull or mesh")
    sweep = Sweep(str(d.get("name") or Path(source).stem), source, tuple(scenes),
                  _names(source, d, "methods", METHODS),
                  _seeds(source, d.get("seeds", {"start": 0, "count": 1})), robot,
                  _section(source, d, "trial", _TRIAL_DEFAULTS),
                  _section(source, d, "filter", None),
                  _section(source, d, "follower", None), tuple(sets or [{}]))
    try:
        sweep.trials()  # every set must make a valid FilterConfig / FollowerConfig
    except (ValueError, TypeError) as exc:
        raise SpecError(f"{source}: {' '.join(str(exc).split())}") from None
    return sweep


def load_spec(path: str | Path) -> Sweep:
    """Read and parse a spec file, or a spec by name (``quick`` ->
    the package's config/sweeps/quick.yaml)."""
    p = Path(path)
    if not p.exists() and not p.suffix and p.name == str(path):
        p = share_dir() / "config" / "sweeps" / f"{p.name}.yaml"
    try:
        d = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise SpecError(f"{p}: not valid YAML ({' '.join(str(exc).split())})") from None
    return parse_spec(d, str(p))


# --------------------------------------------------------------------------- keys
def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def trial_key(sweep: Sweep, scene: str, method: str, params: dict, seed: int) -> dict:
    """The full configuration of one trial, as plain JSON data.

    Scene defaults (bench's ``SCENE_FILTER_DEFAULTS``) < the spec's ``filter``
    < the parameter set, exactly as ``cbf-filter bench --set`` layers them;
    every FilterConfig and FollowerConfig field is written out, so that a
    changed default makes a new key rather than a silently reused row. The
    scene file's digest is part of the key for the same reason."""
    fkw = dict(SCENE_FILTER_DEFAULTS.get(scene_path(scene).stem, {}))
    fkw.update(sweep.filter)
    fkw.update({k: v for k, v in params.items() if not k.startswith("follower.")})
    cfg = FilterConfig(**fkw, method=method).validate()
    folk = dict(sweep.follower)
    folk.update({k.split(".", 1)[1]: v for k, v in params.items() if k.startswith("follower.")})
    fol = follower_config(folk)
    filt = asdict(cfg)
    filt.pop("seed")  # the trial's seed is the sampler's (run_trial replaces it)
    return {"scene": scene, "scene_sha": _file_digest(scene_path(scene)), "method": method,
            "params": dict(sorted(params.items())), "filter": filt,
            "follower": json.loads(json.dumps(asdict(fol))), "robot": dict(sweep.robot),
            "trial": dict(sweep.trial), "seed": int(seed)}


def follower_config(d: dict) -> FollowerConfig:
    """A FollowerConfig from spec fields (``replan`` a bool) or from a key's
    ``follower`` entry (``replan`` the ReplanConfig dict)."""
    d = dict(d)
    rp = d.pop("replan", False)
    if isinstance(rp, dict):
        rcfg = ReplanConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in rp.items()})
    else:
        rcfg = ReplanConfig(enabled=bool(rp))
    return replace(FollowerConfig(**d), replan=rcfg)


def key_id(key: dict) -> str:
    """A short stable id of a trial key: SHA-256 of its canonical JSON."""
    text = json.dumps(key, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def group_of(key: dict) -> tuple[str, str, str]:
    """(scene, method, parameter set) of a trial: the rows a summary pools."""
    params = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in sorted(key["params"].items()))
    return Path(key["scene"]).stem, key["method"], params or "(fixed)"

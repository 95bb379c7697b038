"""Sweep configs: a TOML file (read with the standard library) naming the trials, the
environment, one or more agents and the points to run, checked before anything compiles.

```toml
name = "table_6_1"         # the results go to results/<name>/
seed = 0
trials = 100               # per point
episodes = 300             # per trial
thesis = "Table 6.1"       # optional: the thesis result it redoes (``gridjax show``)

[env]                      # every key optional; the thesis's values by default
size = 32                  # or [height, width]
density = 0.2
obstacle_penalty = -5.0
step_penalty = -1.0
goal_reward = 1000.0
max_steps = 5000
dynamic_period = 0         # 0: static maps
generator = "blob"         # or "iid"
maps = "per_trial"         # see MAP_MODES

[agent]                    # or [[agents]], several, each with a ``label``
name = "qlambda"
variant = "thesis"
alpha = 0.7                # parameters and options of gridjax.agents.make
env = {}                   # optional: this agent's own env values (FQ's +5/+1/-1000)

[grid]                     # every combination of these lists (optional)
"agent.alpha" = [0.1, 0.5, 0.9]

[[vary]]                   # or: one parameter at a time, in order (thesis §5.2.1)
param = "agent.alpha"
values = [0.1, 0.3, 0.5, 0.7, 0.9]
keep = 0.7                 # the value later groups use, or "best" (least average time)
```

A point is one agent with one set of values; a *group* is one ``[[vary]]`` entry (or the
whole grid). Errors name the key's path, for example ``agent.alpha: 1.4 is outside [0, 1]``.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import re
import tomllib
from pathlib import Path

from gridjax import agents, maps
from gridjax.env import EnvParams, GridWorld
from gridjax.validation import check_range

__all__ = ["Config", "ENV_DEFAULTS", "ENV_PARAM_KEYS", "from_dict", "load", "MAP_MODES", "Point",
           "TOP_KEYS", "VARY_KEYS"]

MAP_MODES = {
    "per_trial": "trial i of every point of a group runs on the group's map i (Table 6.1: "
                 "its rows of a group share their maps, each group has its own)",
    "per_job": "every trial of every point draws a map of its own",
    "per_point": "the trials of a point share one map, a new one per point",
    "per_group": "the trials of a group's points share one map, a new one per group",
    "shared": "one map for the whole sweep",
}
ENV_DEFAULTS = dict(size=16, density=0.2, obstacle_penalty=-5.0, step_penalty=-1.0,
                    goal_reward=1000.0, max_steps=5000, dynamic_period=0, generator="blob",
                    maps="per_trial", max_attempts=maps.DEFAULT_MAX_ATTEMPTS)
ENV_PARAM_KEYS = ("obstacle_penalty", "step_penalty", "goal_reward", "max_steps",
                  "dynamic_period", "density")
TOP_KEYS = {"name": str, "description": str, "seed": int, "trials": int, "episodes": int,
            "thesis": str, "env": dict, "agent": dict, "agents": list, "grid": dict,
            "vary": list}
VARY_KEYS = ("param", "values", "keep")


@dataclasses.dataclass(frozen=True)
class Point:
    """One point of a sweep: ``index`` in the sweep, its ``group``, the agent's ``label``,
    the agent table (``make``'s arguments) and the env table, and the swept values that
    make it (``{path: value}``)."""
    index: int
    group: int
    label: str
    agent: dict
    env: dict
    values: dict

    @property
    def size(self) -> tuple[int, int]:
        size = self.env["size"]
        return (size, size) if isinstance(size, int) else tuple(size)

    def make_agent(self) -> agents.Agent:
        spec = dict(self.agent)
        return agents.make(spec.pop("name"), **spec)

    def env_params(self) -> EnvParams:
        return EnvParams(**{key: self.env[key] for key in ENV_PARAM_KEYS})

    @property
    def signature(self) -> tuple:
        """What makes a compiled program: the agent's kind and options, the map size and
        generator, and whether maps change. (Trace sizes follow γλ; a program sizes its
        traces for the largest γλ among its points.)"""
        agent = self.make_agent()
        return (agent.name, agent.variant, agent.options, self.size, self.env["generator"],
                self.env["max_attempts"], self.env["dynamic_period"] > 0)


@dataclasses.dataclass(frozen=True)
class Config:
    """A checked sweep config; ``raw`` is the TOML table it came from."""
    raw: dict

    @property
    def name(self) -> str:
        return self.raw["name"]

    @property
    def seed(self) -> int:
        return self.raw.get("seed", 0)

    @property
    def trials(self) -> int:
        return self.raw["trials"]

    @property
    def episodes(self) -> int:
        return self.raw["episodes"]

    @property
    def thesis(self) -> str | None:
        return self.raw.get("thesis")

    @property
    def env(self) -> dict:
        return dict(ENV_DEFAULTS, **self.raw.get("env", {}))

    @property
    def agent_tables(self) -> list[dict]:
        tables = self.raw["agents"] if "agents" in self.raw else [self.raw["agent"]]
        return [dict(table, label=table.get("label", f"{table['name']}-"
                                                   f"{table.get('variant', 'thesis')}"))
                for table in tables]

    @property
    def groups(self) -> list[dict]:
        """The groups of points: each ``{"param", "values", "keep"}`` of ``[[vary]]``, or
        one group of ``[grid]`` (``param`` None) or of the single point the tables give."""
        if "vary" in self.raw:
            return self.raw["vary"]
        return [{"param": None, "values": None, "keep": None}]

    def replace(self, **top) -> Config:
        """The config with top-level keys replaced (``name``, ``trials``, ``episodes``,
        ``seed``; None leaves a key as it is), checked again."""
        raw = copy.deepcopy(self.raw)
        raw.update({key: value for key, value in top.items() if value is not None})
        return from_dict(raw)

    def points(self, kept: dict | None = None) -> list[Point]:
        """Every point, in order. A group's later groups use its ``keep`` value; where that
        is "best", ``kept[label][param]`` once results have chosen it, until then the
        group's first value."""
        kept = kept or {}
        tables = self.agent_tables
        points, base = [], {table["label"]: {} for table in tables}
        for group, entry in enumerate(self.groups):
            param = entry["param"]
            if param is None:
                grid = self.raw.get("grid", {})
                combos = [dict(zip(grid, values)) for values in itertools.product(
                    *grid.values())]
            else:
                combos = [{param: value} for value in entry["values"]]
            for table in tables:
                label = table["label"]
                for combo in combos:
                    values = dict(base[label], **combo)
                    agent, env = _apply(table, self.env, values)
                    points.append(Point(len(points), group, label, agent, env, values))
                if param is not None:
                    keep = kept.get(label, {}).get(param, entry["keep"])
                    base[label][param] = entry["values"][0] if keep == "best" else keep
        return points


def _set_path(table: dict, path: list[str], value):
    for key in path[:-1]:
        table = table.setdefault(key, {})
    table[path[-1]] = value


def _apply(agent_table: dict, env: dict, values: dict) -> tuple[dict, dict]:
    """A point's agent and env tables: the agent's own ``env`` overrides, then ``values``."""
    agent = copy.deepcopy({k: v for k, v in agent_table.items() if k not in ("label", "env")})
    env = dict(env, **agent_table.get("env", {}))
    for path, value in values.items():
        head, *rest = path.split(".")
        _set_path(agent if head == "agent" else env, rest, value)
    return agent, env


def load(path) -> Config:
    """Read and check a sweep config file."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"config: no such file {str(path)!r}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"config: {path} is not valid TOML: {error}") from None
    raw.setdefault("name", path.stem)
    return from_dict(raw)


def from_dict(raw: dict) -> Config:
    """Check a config table (as TOML gives it) and return it as a :class:`Config`."""
    raw = copy.deepcopy(raw)
    for key, value in raw.items():
        if key not in TOP_KEYS:
            raise ValueError(f"{key}: unknown key; keys are {tuple(TOP_KEYS)}")
        _check_type(key, value, TOP_KEYS[key])
    for key in ("name", "trials", "episodes"):
        if key not in raw:
            raise ValueError(f"{key}: missing")
    if not re.fullmatch(r"[\w.-]+", raw["name"]):
        raise ValueError(f"name: {raw['name']!r} must be letters, digits, '_', '-' or '.'")
    check_range("trials", raw["trials"], 1, integer=True)
    check_range("episodes", raw["episodes"], 1, integer=True)
    check_range("seed", raw.get("seed", 0), 0, 2**32 - 1, integer=True)
    if ("agent" in raw) == ("agents" in raw):
        raise ValueError("agent: give one [agent] table or an [[agents]] list, not "
                         + ("both" if "agent" in raw else "neither"))
    if "grid" in raw and "vary" in raw:
        raise ValueError("grid: give [grid] (every combination) or [[vary]] (one at a "
                         "time), not both")
    _check_env(raw.get("env", {}))
    tables = raw["agents"] if "agents" in raw else [raw["agent"]]
    for i, table in enumerate(tables):
        where = f"agents[{i}]" if "agents" in raw else "agent"
        _check_type(where, table, dict)
        if "name" not in table:
            raise ValueError(f"{where}.name: missing; one of {agents.AGENTS}")
        if "env" in table:
            _check_type(f"{where}.env", table["env"], dict)
            _check_env(table["env"], f"{where}.env")
    labels = [table.get("label", f"{table['name']}-{table.get('variant', 'thesis')}")
              for table in tables]
    if len(set(labels)) < len(labels):
        raise ValueError("agents: two agents have the same label; give each a 'label'")
    for key, values in raw.get("grid", {}).items():
        _check_path(f"grid.{key!r}", key)
        if not isinstance(values, list) or not values:
            raise ValueError(f"grid.{key}: expected a non-empty list of values")
    for i, entry in enumerate(raw.get("vary", [])):
        _check_vary(f"vary[{i}]", entry)
    config = Config(raw)
    for table in config.agent_tables:
        _check_points(config, table)
    return config


def _check_type(path: str, value, kind) -> None:
    ok = isinstance(value, kind) and not (kind is int and isinstance(value, bool))
    if not ok:
        raise ValueError(f"{path}: expected {kind.__name__}, got {type(value).__name__} "
                         f"{value!r}")


def _check_env(env: dict, where: str = "env") -> None:
    for key, value in env.items():
        if key not in ENV_DEFAULTS:
            raise ValueError(f"{where}.{key}: unknown key; keys are {tuple(ENV_DEFAULTS)}")
    full = dict(ENV_DEFAULTS, **env)
    if full["maps"] not in MAP_MODES:
        raise ValueError(f"env.maps: {full['maps']!r} is not one of {tuple(MAP_MODES)}")
    check_range("env.max_attempts", full["max_attempts"], 1, integer=True)


def _check_path(where: str, path) -> None:
    if not isinstance(path, str) or path.split(".")[0] not in ("agent", "env") \
            or len(path.split(".")) < 2:
        raise ValueError(f"{where}: {path!r} is not a parameter path like 'agent.alpha' or "
                         f"'env.density'")
    head, key, *_ = path.split(".")
    if head == "env" and key not in ENV_DEFAULTS:
        raise ValueError(f"{where}: env has no key {key!r}; keys are {tuple(ENV_DEFAULTS)}")
    if path in ("agent.name", "agent.label"):
        raise ValueError(f"{where}: {path} cannot be swept; use [[agents]]")


def _check_vary(where: str, entry) -> None:
    _check_type(where, entry, dict)
    for key in entry:
        if key not in VARY_KEYS:
            raise ValueError(f"{where}.{key}: unknown key; keys are {VARY_KEYS}")
    for key in ("param", "values", "keep"):
        if key not in entry:
            raise ValueError(f"{where}.{key}: missing")
    _check_path(f"{where}.param", entry["param"])
    if not isinstance(entry["values"], list) or not entry["values"]:
        raise ValueError(f"{where}.values: expected a non-empty list")
    if entry["keep"] != "best" and entry["keep"] not in entry["values"]:
        raise ValueError(f"{where}.keep: {entry['keep']!r} is neither \"best\" nor one of "
                         f"the values {entry['values']}")


_MESSAGE = re.compile(r"^([\w.]+): (.*)$", re.S)


def _named(prefix: str, error: ValueError, sources: dict) -> ValueError:
    """``error`` from make/EnvParams ("alpha: ...") with the key's path in the config: the
    swept list it came from if any, else ``prefix``."""
    match = _MESSAGE.match(str(error))
    if not match:
        return ValueError(f"{prefix}: {error}")
    field, message = match.groups()
    field = field.split(".")[-1]
    for path, source in sources.items():
        if path.split(".")[-1] == field:
            return ValueError(f"{source}: {message}")
    return ValueError(f"{prefix}.{field}: {message}")


def _check_points(config: Config, table: dict) -> None:
    """Build every point's agent and environment once (every value of every list), so a
    bad value fails here, naming where it came from."""
    sources = {key: f"grid.{key}" for key in config.raw.get("grid", {})}
    sources.update({entry["param"]: f"vary[{i}].values"
                    for i, entry in enumerate(config.raw.get("vary", []))})
    where = "agent" if "agent" in config.raw else f"agents[{config.agent_tables.index(table)}]"
    for point in config.points():
        if point.label != table["label"]:
            continue
        try:
            point.make_agent()
        except ValueError as error:
            raise _named(where, error, {p: s for p, s in sources.items()
                                        if p.startswith("agent.")}) from None
        env_sources = {p: s for p, s in sources.items() if p.startswith("env.")}
        try:
            height, width = _size(point.env["size"], env_sources.get("env.size", "env.size"))
            point.env_params()
            GridWorld(height, width, point.env["generator"])
            if not 0 <= point.env["density"] < 1:
                raise ValueError(f"density: {point.env['density']!r} is outside [0, 1)")
        except (ValueError, TypeError) as error:
            raise _named("env", ValueError(str(error)), env_sources) from None


def _size(size, where: str) -> tuple[int, int]:
    if isinstance(size, int) and not isinstance(size, bool):
        size = [size, size]
    if (not isinstance(size, list) or len(size) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in size)):
        raise ValueError(f"size: {size!r} is not an integer or [height, width]")
    if min(size) < 2:
        raise ValueError(f"size: {size[0]}x{size[1]} is smaller than 2x2")
    return tuple(size)

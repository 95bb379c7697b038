"""Sweep configs: the points they give, and each kind of bad config named by its path."""

import re
from pathlib import Path

import pytest

from gridjax import config

BASE = {"name": "t", "trials": 2, "episodes": 3, "agent": {"name": "qlambda"}}


def with_(**changes):
    """BASE with keys changed; a key changed to None is removed."""
    raw = dict(BASE, **changes)
    return {key: value for key, value in raw.items() if value is not None}


def test_every_shipped_config_validates():
    for path in sorted(Path(__file__).parents[1].glob("sweeps/**/*.toml")):
        assert config.load(path).points(), path


def test_one_at_a_time_groups_carry_the_kept_value_forward():
    cfg = config.from_dict(with_(vary=[
        {"param": "agent.alpha", "values": [0.1, 0.7], "keep": 0.7},
        {"param": "agent.lam", "values": [0.2, 0.9], "keep": "best"},
        {"param": "agent.gamma", "values": [0.5, 0.9], "keep": 0.9}]))
    points = cfg.points()
    assert [p.group for p in points] == [0, 0, 1, 1, 2, 2]
    assert [p.values for p in points[2:4]] == [{"agent.alpha": 0.7, "agent.lam": 0.2},
                                               {"agent.alpha": 0.7, "agent.lam": 0.9}]
    # Until results choose it, "best" stands for the first value; then for the chosen one.
    assert points[4].agent["lam"] == 0.2
    chosen = cfg.points(kept={"qlambda-thesis": {"agent.lam": 0.9}})
    assert chosen[4].agent == {"name": "qlambda", "alpha": 0.7, "lam": 0.9, "gamma": 0.5}


def test_a_grid_is_every_combination_for_every_agent():
    cfg = config.from_dict(with_(
        agent=None, agents=[{"name": "qlambda"}, {"name": "forgetting", "label": "fq"}],
        grid={"env.density": [0.1, 0.2, 0.3], "env.size": [8, [8, 10]]}))
    points = cfg.points()
    assert len(points) == 12 and {p.label for p in points} == {"qlambda-thesis", "fq"}
    assert {p.size for p in points} == {(8, 8), (8, 10)}
    assert {p.env["density"] for p in points} == {0.1, 0.2, 0.3}


def test_an_agent_may_bring_its_own_rewards():
    cfg = config.from_dict(with_(agent=None, agents=[
        {"name": "qlambda"},
        {"name": "forgetting", "env": {"step_penalty": 1.0, "goal_reward": -1000.0}}]))
    ql, fq = cfg.points()
    assert ql.env["goal_reward"] == 1000.0 and fq.env["goal_reward"] == -1000.0
    assert "env" not in fq.agent and float(fq.env_params().step_penalty) == 1.0
    with pytest.raises(ValueError, match=r"agents\[0\]\.env\.wind: unknown key"):
        config.from_dict(with_(agent=None, agents=[{"name": "qlambda", "env": {"wind": 1}}]))


def test_nested_parameters_of_the_hierarchical_agent():
    cfg = config.from_dict(with_(agent={"name": "hierarchical", "high": {"alpha": 0.3}},
                                 vary=[{"param": "agent.low.alpha", "values": [0.1, 0.9],
                                        "keep": 0.9}]))
    agent = cfg.points()[1].make_agent()
    assert float(agent.params.high.alpha) == 0.3 and float(agent.params.low.alpha) == 0.9


def test_points_that_differ_only_in_traced_values_share_a_program():
    cfg = config.from_dict(with_(grid={"agent.alpha": [0.1, 0.9], "env.density": [0, 0.3],
                                       "agent.epsilon": [0.0, 0.2], "agent.lam": [0.1, 0.9]}))
    assert len({p.signature for p in cfg.points()}) == 1
    cfg = config.from_dict(with_(grid={"env.size": [8, 9], "agent.variant": ["thesis",
                                                                          "described"]}))
    assert len({p.signature for p in cfg.points()}) == 4


def without(key):
    return {k: v for k, v in BASE.items() if k != key}


BAD = [
    (with_(colour="red"), "colour: unknown key"),
    (without("trials"), "trials: missing"),
    (with_(trials="ten"), "trials: expected int, got str 'ten'"),
    (with_(trials=0), "trials: 0 is not an integer in [1, inf]"),
    (with_(episodes=2.5), "episodes: expected int, got float 2.5"),
    (with_(seed=True), "seed: expected int, got bool True"),
    (with_(name="a b"), "name: 'a b' must be letters"),
    (with_(agent={"name": "qlambda", "alpha": 1.4}), "agent.alpha: 1.4 is outside [0, 1]"),
    (with_(agent={"name": "qlambda", "beta": 1}), "agent.qlambda: unknown parameter 'beta'"),
    (with_(agent={"name": "sarsa"}), "agent.agent: 'sarsa' is not one of"),
    (with_(agent={"alpha": 0.1}), "agent.name: missing"),
    (with_(agent={"name": "qlambda", "termination": "room"}),
     "agent.termination: 'room' is not one of"),
    (with_(env={"density": 1.5}), "env.density: 1.5 is outside [0, 1]"),
    (with_(env={"density": 1.0}), "env.density: 1.0 is outside [0, 1)"),
    (with_(env={"max_steps": 0}), "env.max_steps: 0 is not an integer in [1, inf]"),
    (with_(env={"size": 1}), "env.size: 1x1 is smaller than 2x2"),
    (with_(env={"size": "big"}), "env.size: 'big' is not an integer or [height, width]"),
    (with_(env={"maps": "each"}), "env.maps: 'each' is not one of"),
    (with_(env={"generator": "perlin"}), "env.generator: 'perlin' is not one of"),
    (with_(env={"wind": 3}), "env.wind: unknown key"),
    (with_(env=[1]), "env: expected dict, got list"),
    (with_(grid={"agent.alpha": [0.5, 1.4]}), "grid.agent.alpha: 1.4 is outside [0, 1]"),
    (with_(grid={"agent.alpha": 0.5}), "grid.agent.alpha: expected a non-empty list"),
    (with_(grid={"alpha": [0.5]}), "grid.'alpha': 'alpha' is not a parameter path"),
    (with_(grid={"env.wind": [1]}), "env has no key 'wind'"),
    (with_(grid={"env.density": [0.1, -0.2]}), "grid.env.density: -0.2 is outside [0, 1]"),
    (with_(vary=[{"param": "agent.alpha", "values": [0.1, 2.0], "keep": 0.1}]),
     "vary[0].values: 2.0 is outside [0, 1]"),
    (with_(vary=[{"param": "agent.alpha", "values": [0.1], "keep": 0.5}]),
     "vary[0].keep: 0.5 is neither \"best\" nor one of the values"),
    (with_(vary=[{"param": "agent.alpha", "values": [0.1]}]), "vary[0].keep: missing"),
    (with_(vary=[{"param": "agent.alpha", "values": [], "keep": "best"}]),
     "vary[0].values: expected a non-empty list"),
    (with_(vary=[{"param": "agent.alpha", "values": [0.1], "keep": 0.1, "step": 1}]),
     "vary[0].step: unknown key"),
    (with_(grid={"agent.alpha": [0.1]}, vary=[]), "grid: give [grid]"),
    (with_(agents=[{"name": "qlambda"}]), "agent: give one [agent] table or an [[agents]]"),
    (with_(agent=None, agents=[{"name": "qlambda"}, {"name": "qlambda"}]),
     "agents: two agents have the same label"),
]


@pytest.mark.parametrize("raw, message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_configs_are_named_by_path(raw, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        config.from_dict(raw)


def test_a_bad_file_is_named(tmp_path):
    with pytest.raises(ValueError, match="config: no such file"):
        config.load(tmp_path / "missing.toml")
    (tmp_path / "broken.toml").write_text("trials = [1,\n")
    with pytest.raises(ValueError, match="is not valid TOML"):
        config.load(tmp_path / "broken.toml")
    (tmp_path / "named.toml").write_text("trials = 1\nepisodes = 1\n[agent]\nname = 'qlambda'\n")
    assert config.load(tmp_path / "named.toml").name == "named"

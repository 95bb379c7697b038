"""Reproducing the thesis: every config of sweeps/ validates and runs end to end at tiny
sizes, ``gridjax reproduce`` keeps finished results, and the report has every section, says
"not run" for what is missing and calls the transfer experiment where there is one."""

import copy
import json
from pathlib import Path

import pytest

from gridjax import cli, config, results
from gridjax.thesis import published, report, reproduce, transfer, transfer_report

ROOT = Path(__file__).parents[1]
TINY_SIZE, TINY_STEPS = 8, 40


def tiny(cfg: config.Config) -> config.Config:
    """``cfg`` at a tiny size: one trial of two episodes on 8x8 maps, at most two values
    per swept list (map sizes all 8, so that every program of one kind of agent has the
    same shape and compiles once for all configs)."""
    raw = copy.deepcopy(cfg.raw)
    raw.update(trials=1, episodes=2)
    raw["env"].update(size=TINY_SIZE, max_steps=TINY_STEPS)
    for key, values in raw.get("grid", {}).items():
        raw["grid"][key] = [TINY_SIZE] * 2 if key == "env.size" else values[:2]
    for entry in raw.get("vary", []):
        entry["values"] = entry["values"][:2]
        if entry["keep"] not in entry["values"] + ["best"]:
            entry["keep"] = entry["values"][0]
    return config.from_dict(raw)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """Every thesis config at a tiny size, run by ``reproduce.run`` into one results root,
    in two worker processes (their compiles side by side: 35 against 59 s in this process
    alone)."""
    out = tmp_path_factory.mktemp("reproduction") / "results"
    configs = [tiny(cfg) for cfg in reproduce.thesis_configs(ROOT / "sweeps")]
    reproduce.run(configs, out, transfer=False, workers=2)
    return configs, out


def test_every_thesis_config_validates_and_is_reported(capsys):
    configs = reproduce.thesis_configs(ROOT / "sweeps")
    for cfg in configs:
        assert cli.main(["validate", str(ROOT / "sweeps" / f"{cfg.name}.toml")]) == 0
        assert cfg.trials == published.THESIS_TRIALS
    assert "valid" in capsys.readouterr().out
    assert {cfg.name for cfg in configs} == {name for name, _ in report.SECTIONS.values()}
    assert {claim.result for claim in published.CLAIMS} <= set(report.SECTIONS)


def test_the_configs_run_both_variants_and_both_hierarchical_endings():
    """Every config runs the listing's agents and the text's, every hierarchical one the
    reported reading beside them, and every figure's hierarchical agents end both ways."""
    for cfg in reproduce.thesis_configs(ROOT / "sweeps"):
        tables = cfg.agent_tables
        hierarchical = any(t["name"] == "hierarchical" for t in tables)
        assert {t.get("variant", "thesis") for t in tables} == {"thesis", "described"} | (
            {"reported"} if hierarchical else set())
        if cfg.name.startswith("figure_6_") and hierarchical:
            for variant in ("thesis", "described", "reported"):
                assert {t["termination"] for t in tables if t["name"] == "hierarchical"
                        and t["variant"] == variant} == {"goal_block", "goal_cell"}


def test_every_config_runs_end_to_end_at_a_tiny_size(tiny_run):
    configs, out = tiny_run
    for cfg in configs:
        res = results.load(out / cfg.name)
        assert res.steps.shape == (len(cfg.points()), 1, 2)
        assert (res.steps >= 1).all() and (res.steps <= TINY_STEPS + 1).all()
        assert {"summary.csv", "steps.npz", "config.json", "manifest.json"} <= {
            p.name for p in (out / cfg.name).iterdir()}


def test_reproduce_keeps_finished_results_and_refuses_other_settings(tiny_run):
    configs, out = tiny_run
    before = {cfg.name: (out / cfg.name / "manifest.json").stat().st_mtime_ns
              for cfg in configs}
    reproduce.run(configs, out, transfer=False, workers=0)  # nothing left to run: no compiling
    assert before == {cfg.name: (out / cfg.name / "manifest.json").stat().st_mtime_ns
                      for cfg in configs}
    with pytest.raises(ValueError, match="holds a finished sweep of another config"):
        reproduce.run(configs[:1], out, trials=2, transfer=False, workers=0)


def test_the_report_of_tiny_results_has_every_section(tiny_run, monkeypatch, capsys):
    configs, out = tiny_run
    monkeypatch.setattr(reproduce, "thesis_configs", lambda sweeps: configs)
    monkeypatch.setattr(transfer, "run_default", lambda out_dir, trials=None: None)
    output = out.parent / "REPRODUCTION.md"
    assert cli.main(["reproduce", "--out", str(out), "--report", str(output), "--quiet"]) == 0
    assert f"report in {output}" in capsys.readouterr().out
    text = output.read_text()
    for result in report.SECTIONS:
        assert f"## {result}\n" in text
    assert "Not run" not in text.split("## Knowledge transfer")[0]
    assert "n = 1 trials per point, reduced from the thesis's 100" in text
    assert "too few trials to decide" in text
    assert "140.5†" in text and "327†" in text  # the thesis's defective entries
    assert "## Differences from the thesis, and its defects" in text
    assert "## The hierarchical agent the thesis reports (§4.3–§6.3)\n\nNot run: `" in text
    # the thesis's numbers drawn beside gridjax's: its table rows, its claims' numbers
    for plot in ("table_6_1/plots/thesis_group0_agent_alpha.png",
                 "figure_6_07_and_10/plots/thesis_figure_6_10_ratio.png",
                 "figure_6_08_and_11/plots/thesis_figure_6_11_improvement.png"):
        assert f"](results/{plot})" in text and (out / plot).exists()
    for claim in published.CLAIMS:
        assert claim.quote in text


def test_a_report_of_nothing_says_not_run(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path / "none"), "--output",
                     str(tmp_path / "R.md")]) == 0
    text = (tmp_path / "R.md").read_text()
    assert text.count("holds no finished results") == len(report.SECTIONS)
    assert "Not run: `" in text.split("## Knowledge transfer")[1]
    assert text.count("| **not run** |") == len(published.CLAIMS)
    for result in report.SECTIONS:
        assert f"## {result}\n" in text


def test_an_unfinished_result_is_reported_as_such(tmp_path):
    (tmp_path / "table_6_1").mkdir()
    (tmp_path / "table_6_1" / "config.json").write_text("{}")
    assert "Not run (unfinished" in report.render(tmp_path)


def test_only_names_configs_or_the_transfer_experiment(capsys):
    configs = reproduce.thesis_configs(ROOT / "sweeps")
    chosen, transfer = reproduce.select(configs, ["table_6_2", "transfer"])
    assert [c.name for c in chosen] == ["table_6_2"] and transfer
    assert reproduce.select(configs, None) == (configs, True)
    assert cli.main(["reproduce", "--only", "table_9_9"]) == 2
    assert "--only: 'table_9_9' is not one of" in capsys.readouterr().err


def test_the_transfer_experiment_is_run_and_reported_where_it_exists(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(transfer, "run_default",
                        lambda out_dir, trials=None: calls.append((out_dir, trials)))
    monkeypatch.setattr(transfer_report, "report_section",
                        lambda path: f"## Knowledge transfer (§5.3)\n\nswapped low levels in "
                                     f"{path.name}")
    reproduce.run([], tmp_path, trials=3, workers=0)
    assert calls == [(tmp_path / "transfer", 3)]
    assert "Not run: `" in report.render(tmp_path)
    (tmp_path / "transfer").mkdir()
    assert "## Knowledge transfer (§5.3)\n\nswapped low levels in transfer" in (
        report.render(tmp_path))


def test_the_report_shows_the_hierarchical_study_where_it_was_run(tmp_path):
    study = tmp_path / "hq_study"
    (study / "confirm").mkdir(parents=True)
    (study / "summary.md").write_text("| step | reading |\n| 0 | `described` |\n")
    (study / "confirm" / "summary.md").write_text("| confirm | `reported` |\n")
    text = report.render(tmp_path)
    section = text.split("## The hierarchical agent the thesis reports (§4.3–§6.3)")[1]
    assert "| 0 | `described` |" in section and "| confirm | `reported` |" in section
    assert section.index("### One factor at a time") < section.index("### The nearest")


def test_the_report_sets_an_earlier_runs_verdicts_beside_its_own(tmp_path):
    claim = published.CLAIMS[0]
    (tmp_path / report.EARLIER_VERDICTS).write_text(json.dumps({
        "trials": 20, "source": "an earlier report", "claims": [
            {"result": claim.result, "claim": claim.summary, "verdict": "reproduced"}]}))
    text = report.render(tmp_path)
    assert "### The verdicts of the run at 20 trials per point" in text
    assert f"| {claim.result} | {claim.summary} | reproduced | not run | **yes** |" in text

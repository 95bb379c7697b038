"""What the thesis reports in Chapter VI, transcribed: its tables (so that a results table
can be printed beside them), its figures' captions and set-ups, the conclusions it states
about them (quoted, with what each asserts in measurable form), and its defects.

Each table row: the parameters that identify it (paths as in a sweep config), average time
to completion, best performance, the optimal distance printed beside it, and the number of
episodes to reach the best."""

from __future__ import annotations

import dataclasses

__all__ = ["beside", "Claim", "CLAIM_KINDS", "CLAIMS", "DEFECTS", "Figure", "FIGURES", "MEASURES",
           "SUSPECT", "TABLES", "THESIS_TRIALS"]

_TABLE_6_1 = [
    (0.1, 0.9, 0.9, 140.5, 37, 27, 238), (0.3, 0.9, 0.9, 101.6, 34, 27, 327),
    (0.5, 0.9, 0.9, 96.6, 34, 27, 68), (0.7, 0.9, 0.9, 73.5, 28, 27, 156),
    (0.9, 0.9, 0.9, 77.2, 30, 27, 99), (0.7, 0.1, 0.9, 97.3, 33, 30, 134),
    (0.7, 0.3, 0.9, 81.3, 35, 30, 100), (0.7, 0.5, 0.9, 69.5, 33, 30, 209),
    (0.7, 0.7, 0.9, 71.8, 39, 30, 86), (0.7, 0.9, 0.9, 73.6, 39, 30, 132),
    (0.7, 0.5, 0.1, 128.9, 29, 29, 190), (0.7, 0.5, 0.3, 89.5, 29, 29, 154),
    (0.7, 0.5, 0.5, 68.9, 29, 29, 94), (0.7, 0.5, 0.7, 51.8, 29, 29, 45),
    (0.7, 0.5, 0.9, 49.9, 29, 29, 66)]
_TABLE_6_2 = [
    (0.90, 140.5, 1932, 31, 194), (0.92, 101.6, 1467, 31, 198), (0.94, 96.6, 873, 31, 193),
    (0.96, 73.5, 287, 31, 189), (0.98, 77.2, 77, 31, 120), (1.00, 51.3, 31, 31, 72)]
_TABLE_6_3 = [
    (0.1, 0.9, 81.9, 52, 31, 35), (0.3, 0.9, 68.3, 44, 31, 41), (0.5, 0.9, 73.4, 48, 31, 37),
    (0.7, 0.9, 80.7, 54, 31, 43), (0.9, 0.9, 94.6, 65, 31, 51), (0.3, 0.1, 99.5, 57, 29, 39),
    (0.3, 0.3, 93.9, 53, 29, 43), (0.3, 0.5, 77.9, 48, 29, 45), (0.3, 0.7, 72.3, 45, 29, 38),
    (0.3, 0.9, 67.9, 42, 29, 40)]


def _rows(table, keys):
    n = len(keys)
    return [dict(zip(keys, row[:n]), average_time=row[n], best_performance=row[n + 1],
                 optimal_distance=row[n + 2], episodes_to_best=row[n + 3]) for row in table]


TABLES = {
    "Table 6.1": _rows(_TABLE_6_1, ("alpha", "lam", "gamma")),
    "Table 6.2": _rows(_TABLE_6_2, ("mu",)),
    "Table 6.3": _rows(_TABLE_6_3, ("high.alpha", "low.alpha")),
}
"""Rows of Tables 6.1–6.3. Table 6.2's average-time column repeats Table 6.1's first five
rows (140.5 … 77.2), a defect of the thesis: those numbers are not Table 6.2's."""

SUSPECT = {"Table 6.1": {"episodes_to_best": (1,)},
           "Table 6.2": {"average_time": (0, 1, 2, 3, 4)}}
"""Entries the thesis cannot have measured (see :data:`DEFECTS`): {table: {column: rows}}."""


def beside(table: str, parameters: list) -> list[dict | None]:
    """The row of ``table`` for each point, given each point's ``parameters(path)``
    (a function giving the agent's value of a path such as "alpha" or "high.alpha").
    When there are as many points as rows, row i goes with point i if their parameters
    agree (Table 6.1 repeats a row across groups); otherwise the first row that agrees."""
    rows = TABLES[table]
    keys = [k for k in rows[0] if k not in MEASURES]
    agree = lambda row, get: all(abs(float(get(k)) - row[k]) < 1e-9 for k in keys)
    if len(parameters) == len(rows):
        return [row if agree(row, get) else None for row, get in zip(rows, parameters)]
    return [next((row for row in rows if agree(row, get)), None) for get in parameters]


MEASURES = ("average_time", "best_performance", "optimal_distance", "episodes_to_best")

THESIS_TRIALS = 100
"""Trials per point in every Chapter VI result whose set-up the thesis states (§6.1.1, §6.3.1)."""


@dataclasses.dataclass(frozen=True)
class Figure:
    """A Chapter VI figure: its caption, and the thesis's own words on its set-up (empty
    where the thesis gives none). The figures are images; their data are not in the text."""
    caption: str
    setup: str


FIGURES = {
    "Figure 6.1": Figure(
        "Time to Completion vs. Obstacle Density for Standard Q-Learning Agent",
        "Performance with respect to obstacle density was analyzed in a static environment "
        "of size 16 by 16. Figure 6.1 is a chart showing the average time to completion "
        "over 100 trials of 200 episodes each. The obstacle density was varied from zero to "
        "0.3 in steps of 0.05. (§6.1.1)"),
    "Figure 6.2": Figure(
        "Time to Completion vs. Environment Size for Standard Q-Learning Agent",
        "In this experiment, obstacle density was fixed at 0.2. The time to completion is "
        "averaged over 100 trials of 200 episodes each. The environment size was varied from "
        "8×8 to 64×64 in steps of 8 units. The environment shape remained square. (§6.1.1)"),
    "Figure 6.3": Figure(
        "Time to Completion vs. Dynamic Period for Standard Q-Learning Agent",
        "Figure 6.3 shows a graph of average time to completion vs. the dynamic period of "
        "the environment. Data was averaged over 100 trials consisting of 200 episodes "
        "each. (§6.1.1)"),
    "Figure 6.4": Figure(
        "Time to Completion vs. Dynamic Period for Forgetting Q-Learning",
        "The experimental parameters were the same as those used in Subsection 6.1.1 for a "
        "Standard Q-Learning Agent, with the exception that the forgetting constant was set "
        "to a value of 0.99. (§6.2.1)"),
    "Figure 6.5": Figure(
        "Comparison of Standard Q-Learning and Forgetting Q-Learning in a Dynamic "
        "Environment",
        "Figure 6.5 presents a comparative chart of Q-Learning and Forgetting Q-Learning "
        "performance vs. the environment's dynamic period. For clarity, the optimal time to "
        "completion is also presented in Figure 6.5 (§6.2.2)"),
    "Figure 6.7": Figure(
        "Time to Completion vs. Environment Size for Hierarchical Q-Learning Agent",
        "Following the establishment of the parameters for the agent, performance was tested "
        "vs. environment size and obstacle density in a static gridworld environment. "
        "(§6.3.1)"),
    "Figure 6.8": Figure(
        "Time to Completion vs. Obstacle Density for Hierarchical Q-Learning Agent", ""),
    "Figure 6.9": Figure(
        "Time to Completion vs. Dynamic Period for Hierarchical Q-Learning Agent",
        "In a dynamic gridworld environment, the performance of a Hierarchical Q-Learning "
        "agent was analyzed with respect to the dynamic period of the environment. "
        "(§6.3.1)"),
    "Figure 6.10": Figure(
        "Comparison of Learning Methods vs. Environment Size (the chart's title; the text "
        "has no caption line for Figure 6.10)",
        "In order to reduce the number of graphs, optimal solutions have been included on "
        "the same charts as Standard Q-Learning. (§6.3.2)"),
    "Figure 6.11": Figure(
        "Comparison of Hierarchical Q-Learning to Standard Q-Learning and Optimal Values "
        "with Respect to Obstacle Density", ""),
    "Figure 6.12": Figure(
        "Comparison of Hierarchical Q-Learning to Standard Q-Learning and Optimal Values "
        "with Respect to Dynamic Period of Environment", ""),
}
"""Figures 6.1–6.12 but 6.6 (an illustration of the hierarchical agent's inputs)."""

CLAIM_KINDS = {
    "best": "the value of ``param`` with the least average time to completion is ``value``",
    "improvement": "``agent`` completes episodes faster than ``baseline`` at ``param`` = "
                   "``at``, by the share ``value`` of the baseline's time "
                   "(1 - T_agent / T_baseline); ``at`` = \"best\": where that share is largest",
    "ratio": "the baseline's time over ``agent``'s (T_baseline / T_agent) is ``value`` at "
             "``param`` = ``at``",
    "trend": "``agent``'s advantage over ``baseline`` grows toward the smallest ``param``: "
             "its speed-up (T_baseline / T_agent) is larger at the smallest value than at "
             "the largest",
    "worse": "``agent`` at ``param`` = ``at`` takes longer than at ``param`` = ``versus``",
}


@dataclasses.dataclass(frozen=True)
class Claim:
    """A conclusion the thesis states about one of its results, quoted, with what it
    asserts in measurable form (``kind``, one of :data:`CLAIM_KINDS`)."""
    result: str
    section: str
    quote: str
    summary: str
    kind: str
    agent: str
    param: str
    value: float | None = None
    at: float | str | None = None
    baseline: str | None = None
    versus: float | None = None


CLAIMS = [
    Claim("Table 6.1", "§6.1.1", "For the remaining experiments using standard Q-Learning, "
          "the parameters determined from this experiment were used: α = 0.7, λ = 0.5, and "
          "γ = 0.9.", "best α is 0.7", "best", "qlambda", "agent.alpha", 0.7),
    Claim("Table 6.1", "§6.1.1", "For the remaining experiments using standard Q-Learning, "
          "the parameters determined from this experiment were used: α = 0.7, λ = 0.5, and "
          "γ = 0.9.", "best λ is 0.5", "best", "qlambda", "agent.lam", 0.5),
    Claim("Table 6.1", "§6.1.1", "For the remaining experiments using standard Q-Learning, "
          "the parameters determined from this experiment were used: α = 0.7, λ = 0.5, and "
          "γ = 0.9.", "best γ is 0.9", "best", "qlambda", "agent.gamma", 0.9),
    Claim("Table 6.2", "§6.2.1", "No further data is presented in the context of static "
          "environments for forgetting Q-Learning, as in a static environment the "
          "forgetting mechanism causes a decrease in performance.",
          "forgetting (μ 0.98) is slower than none (μ 1.00) on static maps", "worse",
          "forgetting", "agent.mu", at=0.98, versus=1.0),
    Claim("Table 6.2", "§6.2.2", "As the data obtained from Subsection 6.2.1 indicates, the "
          "forgetting parameter is best left at, or very near, one.", "best μ is 1.00",
          "best", "forgetting", "agent.mu", 1.0),
    Claim("Table 6.3", "§7.2.2", "The learning rate that produced the best results for the "
          "high-level agent was 0.3, while for the low-level agent it was 0.9.",
          "best α_high is 0.3", "best", "hierarchical", "agent.high.alpha", 0.3),
    Claim("Table 6.3", "§7.2.2", "The learning rate that produced the best results for the "
          "high-level agent was 0.3, while for the low-level agent it was 0.9.",
          "best α_low is 0.9", "best", "hierarchical", "agent.low.alpha", 0.9),
    Claim("Figure 6.5", "§7.2.1", "Figures 6.4 and 6.5 illustrate that the forgetting "
          "mechanism affords a slight performance increase (approximately 5% at the best "
          "case) when dealing with a dynamic environment.",
          "forgetting Q is about 5 % faster than Q(λ) at its best period", "improvement",
          "forgetting", "env.dynamic_period", 0.05, at="best", baseline="qlambda"),
    Claim("Figure 6.10", "§7.2.2", "As the environment size grows very large, the "
          "Hierarchical Q-Learning Agent achieves an improvement of nearly an order of "
          "magnitude over the results seen by the Standard Q-Learner.",
          "HQ nearly 10× faster than Q(λ) at 64×64", "ratio", "hierarchical", "env.size",
          10.0, at=64, baseline="qlambda"),
    Claim("Figure 6.11", "§7.2.2", "Although the benefit is small (14% improvement at an "
          "obstacle density of 0.30), it is noticeable.",
          "HQ 14 % faster than Q(λ) at density 0.30", "improvement", "hierarchical",
          "env.density", 0.14, at=0.3, baseline="qlambda"),
    Claim("Figure 6.12", "§7.2.2", "As the dynamic period of the environment decreases – "
          "indicating a more rapidly changing environment – the Hierarchical Q-Learning "
          "agent pulls steadily away from the traditional Q-Learning agent.",
          "HQ's advantage over Q(λ) grows as the period shrinks", "trend", "hierarchical",
          "env.dynamic_period", baseline="qlambda"),
    Claim("Figure 6.12", "§7.2.2", "Although the performance of the Hierarchical Agent is "
          "fairly poor compared to the optimal path, it is far superior to the performance "
          "of Standard Q-Learning – the performance improvement is approximately 35% at a "
          "dynamic period of one episode.", "HQ 35 % faster than Q(λ) at period 1",
          "improvement", "hierarchical", "env.dynamic_period", 0.35, at=1,
          baseline="qlambda"),
]
"""The conclusions of Chapters VI and VII that a measurement can check, in the order of the
results they are about. Figures 6.1–6.4 and 6.7–6.9 come with no stated conclusion of
their own (§7.2.2's "large performance gains" for Figures 6.7–6.12 is Figure 6.10's claim)."""

DEFECTS = [
    ("Table 6.2", "Its \"Average Time to Completion\" column repeats Table 6.1's first five "
     "rows (140.5, 101.6, 96.6, 73.5, 77.2); only the μ = 1.00 row (51.3) can be its own. "
     "Those five numbers say nothing about forgetting Q-learning."),
    ("Table 6.1", "The α = 0.3 row reaches its best after 327 episodes, in trials of 300."),
    ("Table 6.1", "The rows (0.7, 0.9, 0.9) of the α and the λ groups have the same "
     "parameters and differ (73.5 vs 73.6, best 28 (27) vs 39 (30), 156 vs 132 episodes): "
     "each group ran on maps of its own, and each group reports one optimal distance (27, "
     "30, 29), so a group's trials appear to share one map although the text says "
     "\"differing environments\"."),
    ("Table 6.3", "\"The same experimental setup\" as Table 6.1, yet optimal distances of 31 "
     "and 29: other maps again."),
    ("§5.2.1", "\"α was initially varied from 0 to 1\", while Table 6.1 runs 0.1 to 0.9; the "
     "nominal α = 0.1, λ = 0.9, γ = 0.9 match the first group."),
    ("§6.2.3", "It refers to \"Subsection 6.2.4\", which does not exist; §6.3 refers to "
     "\"Sections 3.3 and 3.4\" for the hierarchical agent, which Sections 4.3 and 4.4 "
     "describe."),
    ("Figures 6.1–6.12", "The figures are images; the text holds none of their data, so "
     "only the sentences of Chapter VII can be checked against a measurement. Figure "
     "6.10 has no caption line in the text."),
    ("Figures 6.3–6.12", "No dynamic periods are stated; Figures 6.7–6.12 and Table 6.2 "
     "state no set-up (sizes, densities, trials); Figure 6.4's \"same as Subsection 6.1.1\" "
     "would mean 300 episodes, Figure 6.3's text says 200."),
    ("A.3.3", "The hierarchical example script uses α = 0.7 at both levels; §7.2.2 reports "
     "0.3 (high) and 0.9 (low) as best."),
    ("Appendix A", "The listing's quirks (traces never cleared; the hierarchical agent's "
     "relative actions unwrapped, so 5–7 are no move; HGreedy's random branch always "
     "picking relative action 1 and every episode's first move North; §6.3's +5 bonus "
     "always 0 and the low-level reward coded as 5·Reward + (Direction == Low.Action); a "
     "capped episode counted as 5001 steps; a dynamic trial whose start equals its goal "
     "never ending) change the results: the \"thesis\" agents keep them, the "
     "\"described\" agents do what the text says."),
    ("Chapter VI", "The hierarchical agent's episodes end when it enters the goal's 5×5 "
     "block (A.3.3), Q(λ)'s when it reaches the goal cell (A.3.1): Figures 6.10–6.12 "
     "compare different tasks. The figure configs run the hierarchical agent both ways."),
]
"""Defects of the thesis that bear on reproducing Chapter VI: (where, what)."""

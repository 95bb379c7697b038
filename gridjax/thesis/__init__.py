"""The study of one thesis built on the library: its published tables and conclusions
(:mod:`~gridjax.thesis.published`), their measurement and verdicts
(:mod:`~gridjax.thesis.claims`), the thesis's numbers plotted beside gridjax's
(:mod:`~gridjax.thesis.figures`), REPRODUCTION.md (:mod:`~gridjax.thesis.report`), the
driver that runs every result (:mod:`~gridjax.thesis.reproduce`), §5.3's knowledge transfer
(:mod:`~gridjax.thesis.transfer`, reported by :mod:`~gridjax.thesis.transfer_report`) and
the study of which reading of the hierarchical agent does what the thesis reports
(:mod:`~gridjax.thesis.hq_study`).

It imports the library; nothing in the library imports it, so ``import gridjax`` loads none
of it. Only the CLI, the layer on top of both, names it.
"""

__all__ = ["claims", "figures", "hq_study", "published", "report", "reproduce", "transfer",
           "transfer_report"]

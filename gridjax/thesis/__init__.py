"""The study of one thesis built on the library: its published tables and conclusions
(:mod:`~gridjax.thesis.published`), their measurement and verdicts
(:mod:`~gridjax.thesis.claims`), REPRODUCTION.md (:mod:`~gridjax.thesis.report`), the
driver that runs every result (:mod:`~gridjax.thesis.reproduce`) and §5.3's knowledge
transfer (:mod:`~gridjax.thesis.transfer`, reported by
:mod:`~gridjax.thesis.transfer_report`).

It imports the library; nothing in the library imports it, so ``import gridjax`` loads none
of it. Only the CLI, the layer on top of both, names it.
"""

__all__ = ["claims", "published", "report", "reproduce", "transfer", "transfer_report"]

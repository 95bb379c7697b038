"""Build gridjax's API reference (HTML, with pdoc) from the docstrings of every module, into
``docs/api/`` or the directory given. Any warning pdoc raises (a name it cannot resolve, a
module it cannot import) fails the build.

    .venv/bin/python docs/build_api.py [OUT_DIR]
"""

from __future__ import annotations

import importlib
import pkgutil
import re
import sys
import warnings
from pathlib import Path

import pdoc
import pdoc.render

import gridjax

PDOC = Path(pdoc.__file__).parent


def modules() -> list[str]:
    """gridjax and each of its modules, the study's included."""
    return ["gridjax"] + sorted(m.name for m in pkgutil.walk_packages(gridjax.__path__,
                                                                       "gridjax."))


def build(out: Path) -> list[str]:
    """The reference written under ``out``; returns pdoc's warnings (none when it is whole)."""
    pdoc.render.configure(docformat="restructuredtext", search=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc(*modules(), output_directory=out)
    return [str(w.message) for w in caught
            if Path(w.filename).is_relative_to(PDOC) and not _spurious(str(w.message))]


def _spurious(message: str) -> bool:
    """Whether pdoc's ``message`` says nothing of the docstrings: a module that its
    package's ``__all__`` names is found twice (and documented once); a NamedTuple's
    generated ``__init__`` has its annotations looked up in ``collections``, not in the
    module that defines it."""
    if "a module with this name has already been added" in message:
        return True
    named = re.search(r"for (gridjax[\w.]*)\.(\w+)\.__init__\. Import of", message)
    if named is None:
        return False
    cls = getattr(importlib.import_module(named[1]), named[2], None)
    return isinstance(cls, type) and issubclass(cls, tuple) and hasattr(cls, "_fields")


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "api")
    problems = build(out)
    for problem in problems:
        print("pdoc:", problem, file=sys.stderr)
    print(f"{len(modules())} modules documented in {out}" + (
        f"; {len(problems)} warnings" if problems else ""))
    sys.exit(1 if problems else 0)

"""The command that installs an extra, as kilotwin was installed here.

A source checkout (``pip install -e .``, or kilotwin imported from the tree) adds an
extra with ``pip install -e '.[tune]'`` in the checkout; an install from a wheel or
the package index with ``pip install 'kilotwin[tune]'``. Which one is read from
``direct_url.json`` (PEP 610), which pip writes beside an installed distribution.
"""

from __future__ import annotations

import json
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlparse


def direct_url() -> dict | None:
    """PEP 610's record of where pip installed kilotwin from (None: from an index or a
    wheel file without one, or no installed metadata at all)."""
    for dist in metadata.distributions(name="kilotwin"):
        # an .egg-info folder in a checkout is build debris, never an install
        if str(getattr(dist, "_path", "")).endswith(".egg-info"):
            continue
        text = dist.read_text("direct_url.json")
        return json.loads(text) if text else {}
    return None


def source_checkout(record: dict | None) -> str | None:
    """The checkout kilotwin runs from (its folder), or None for an installed copy."""
    if record is None:  # not installed: imported from a source tree
        import kilotwin

        package = Path(kilotwin.__file__).resolve().parent
        root = next((p for p in package.parents if (p / "pyproject.toml").is_file()), None)
        return str(root) if root is not None else str(package)
    if record.get("dir_info", {}).get("editable"):
        url = urlparse(record.get("url", ""))
        return unquote(url.path) if url.scheme == "file" else "."
    return None


_THIS_INSTALL = object()


def install_hint(extra: str, record: object = _THIS_INSTALL) -> str:
    """The pip command that adds ``extra`` (and the ``all`` alternative) to this install;
    ``record``: a direct_url.json mapping (or None: none) to judge instead of this one's."""
    record = direct_url() if record is _THIS_INSTALL else record
    checkout = source_checkout(record)
    if checkout is not None:
        return f"pip install -e '.[{extra}]' (or '.[all]') in the source checkout {checkout}"
    return f"pip install 'kilotwin[{extra}]' (or 'kilotwin[all]')"

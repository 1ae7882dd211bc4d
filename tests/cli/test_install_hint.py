"""A missing extra is named with the pip command that fits how kilotwin was installed:
``pip install -e '.[X]'`` in a source checkout, ``pip install 'kilotwin[X]'`` otherwise."""

import json
import sys

from kilotwin.cli import install_hint as hint
from kilotwin.cli import main

EDITABLE = {"url": "file:///home/me/kilo%20twin", "dir_info": {"editable": True}}
WHEEL = {"url": "file:///tmp/kilotwin-0.1.0-py3-none-any.whl", "archive_info": {}}


def test_a_source_checkout_gets_pip_install_dash_e():
    text = hint.install_hint("tune", EDITABLE)
    assert text.startswith("pip install -e '.[tune]' (or '.[all]')")
    assert text.endswith("in the source checkout /home/me/kilo twin")
    assert "kilotwin[" not in text


def test_a_wheel_or_an_index_install_gets_the_package_name():
    for record in (WHEEL, {}):  # a wheel file; the index (pip writes no direct_url.json)
        assert (
            hint.install_hint("tune", record) == "pip install 'kilotwin[tune]' (or 'kilotwin[all]')"
        )


def test_kilotwin_imported_from_a_tree_that_is_not_installed_is_a_checkout():
    text = hint.install_hint("render", None)
    assert text.startswith("pip install -e '.[render]'") and "source checkout /" in text


def _fake_install(tmp_path, record):
    """A site folder holding kilotwin's dist-info as pip writes it (with direct_url.json
    when ``record``), searched before every other."""
    dist = tmp_path / "site" / "kilotwin-0.1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: kilotwin\nVersion: 0.1.0\n")
    if record is not None:
        (dist / "direct_url.json").write_text(json.dumps(record))
    return str(tmp_path / "site")


def test_the_message_reads_this_install_both_ways(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "optuna", None)
    argv = ["tune", "--scenario", "straight", "--trials", "1", "--workers", "0"]
    for name, record, expected in (
        ("wheel", None, "pip install 'kilotwin[tune]' (or 'kilotwin[all]')"),
        ("editable", EDITABLE, "pip install -e '.[tune]' (or '.[all]') in the source checkout"),
    ):
        with monkeypatch.context() as m:
            m.syspath_prepend(_fake_install(tmp_path / name, record))
            assert hint.direct_url() == (record or {})
            assert main([*argv, "--out", str(tmp_path / name / "out")]) == 2
        err = capsys.readouterr().err
        assert f"comes with the 'tune' extra: {expected}" in err, err

"""Issue 27.3: the workflow commands only parse, call one ``kilotwin.experiments`` workflow
and print; each handler is under 30 lines (docstring, the command's help, included)."""

import ast
import inspect
import textwrap

import pytest

from kilotwin.cli import build_parser

# command -> the workflow its handler calls
WORKFLOWS = {
    "reproduce": "reproduce",
    "tune": "tune",
    "sensitivity": "sensitivity",
    "compare-levels": "compare_levels",
}
MAX_LINES = 30


def _handlers() -> dict:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    return {name: p.get_default("handler") for name, p in sub.choices.items()}


@pytest.mark.parametrize("command", sorted(WORKFLOWS))
def test_each_workflow_handler_is_short_and_calls_its_workflow(command):
    handler = _handlers()[command]
    source = textwrap.dedent(inspect.getsource(handler))
    lines = source.strip().splitlines()
    assert len(lines) < MAX_LINES, f"{command}: {handler.__name__} has {len(lines)} lines"
    tree = ast.parse(source)
    imported = {
        alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module == "kilotwin.experiments"
        for alias in node.names
    }
    called = {
        node.func.id
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
    }
    workflow = WORKFLOWS[command]
    assert workflow in imported and workflow in called, command

"""The Controller base declares every ability the twin uses; the twin never probes."""

import ast
import dataclasses
from pathlib import Path

import pytest

from kilotwin.controllers import base
from kilotwin.controllers.base import Controller, abilities, class_abilities, get_controller
from kilotwin.controllers.faults import FailedModule

TWIN = Path(base.__file__).resolve().parents[1] / "twin"
CONTROLLER_NAMES = {"c", "ctrl", "controller", "controllers", "first", "inner", "factory"}


def _names(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def test_twin_has_no_hasattr_or_getattr_on_a_controller():
    probes = []
    for path in sorted(TWIN.rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in ("hasattr", "getattr")
                and node.args
                and _names(node.args[0]) & CONTROLLER_NAMES
            ):
                probes.append(f"{path.relative_to(TWIN.parent)}:{node.lineno}")
    assert probes == []


def test_every_ability_is_a_documented_base_method_with_a_default():
    for name in (
        "next_wake_tick",
        "listens_to",
        "message_tx_success",
        "message_rx_batch",
        "compiled_interface",
        "effective_params",
        *base.CONTROLLER_METHODS,
    ):
        method = getattr(Controller, name)
        assert method.__doc__, name
    plain = Controller()
    assert plain.message_tx(None) is None
    assert plain.listens_to(None) is None
    assert plain.effective_params() is None
    assert Controller.compiled_interface() is None
    assert class_abilities(Controller) == base.Abilities(False, False, False, None, None)


@pytest.mark.parametrize(
    ("name", "wakes", "listens", "batch", "compiled"),
    [
        ("open-loop", True, False, False, False),
        ("rule-py", True, True, False, False),
        ("rule-random-id", True, False, False, False),  # listens_to = None: hears everyone
        ("rule-c", True, True, True, True),
        ("program", False, False, False, False),
    ],
)
def test_builtin_abilities_are_what_each_class_overrides(name, wakes, listens, batch, compiled):
    found = class_abilities(get_controller(name).factory)
    assert found.wakes_on_schedule is wakes
    assert found.listens_selectively is listens
    assert (found.rx_batch is not None) is batch
    assert (found.compiled_interface is not None) is compiled


def test_a_class_without_the_base_is_read_the_same_way():
    class Duck:
        def setup(self, fw): ...
        def loop(self, fw): ...
        def message_tx(self, fw):
            return None

        def message_rx(self, fw, data, d): ...
        def ark_rx(self, fw, message): ...
        def next_wake_tick(self, fw):
            return 7

    class Based(Controller):
        def next_wake_tick(self, fw):
            return 7

    assert abilities(Duck()) == abilities(Based())
    assert abilities(Duck()).wakes_on_schedule
    assert base.missing_methods(Duck()) == []
    assert base.missing_methods(object()) == list(base.CONTROLLER_METHODS)
    assert base.report(Duck(), "slot_counts") is None
    assert base.effective_params(Duck()) is None
    with pytest.raises(ValueError, match="name: expected one of"):
        base.report(Duck(), "slots")


def test_a_failed_module_wakes_on_its_fault_and_answers_for_its_inner_controller():
    inner = get_controller("rule-c").factory()
    failed = FailedModule(inner, motors_off=True, after_s=3.0)
    found = abilities(failed)
    assert found.wakes_on_schedule and found.listens_selectively
    assert found.rx_batch is None and found.compiled_interface is None  # a class's, not a wrapper's
    assert base.effective_params(failed) == inner.effective_params()
    assert base.report(failed, "slot_counts") == inner.slot_counts
    assert abilities(FailedModule(Controller())).tx_success is False


def test_a_failed_module_keeps_every_ability_of_its_inner_one_but_batch_and_compiled():
    class OwnPeriod(Controller):
        def tx_period_ticks(self):
            return 31

        def message_tx_success(self, fw):
            pass

    failed = FailedModule(OwnPeriod(), motors_off=True)
    found, inner = abilities(failed), abilities(OwnPeriod())
    assert found.tx_period and found.tx_success  # as the inner controller's
    assert found == dataclasses.replace(inner, rx_batch=None, compiled_interface=None)
    assert not found.wakes_on_schedule  # no schedule of its own: none behind the fault

    class Waking(Controller):
        def next_wake_tick(self, fw):
            return 7

    assert abilities(FailedModule(Waking())).wakes_on_schedule  # the fault's start: a wake
    assert failed.tx_period_ticks() == 31
    assert FailedModule(Controller()).tx_period_ticks() is None

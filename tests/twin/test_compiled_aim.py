"""twin/c/aim.c writes the planar drive's aim to the bit as models/drive_aim.py does."""

import copy

import mujoco
import numpy as np
import pytest

from kilotwin.models import portable_math as pm
from kilotwin.models.drive_aim import DriveAim
from kilotwin.models.lattice import build_lattice, compile_model
from kilotwin.twin import compiled_aim
from kilotwin.twin.scenario import builtin
from kilotwin.twin.trial import Trial
from kilotwin.twin.world import Divergence

pytestmark = pytest.mark.skipif(compiled_aim._kernel() is None, reason="no C compiler")


@pytest.mark.parametrize("spread_rad", [0.5, 40.0, 9.0e4])  # near 0, many turns, near the limit
def test_c_and_numpy_write_the_same_coefficients(spread_rad):
    model, _ = compile_model(build_lattice(7, 7, "planar", heading_rad=0.3))
    data = mujoco.MjData(model)
    aim = DriveAim.from_model(model, 49)
    rng = np.random.default_rng(int(spread_rad))
    angles = rng.uniform(-spread_rad, spread_rad, 49)
    angles[:4] = [0.0, -0.0, np.pi / 4, -np.pi / 2]  # reduction edges
    data.qpos[aim.yaw_qpos] = angles
    aim.write(model, data.qpos)
    by_numpy = model.wrap_prm.copy()
    model.wrap_prm[:] = 0.0
    compiled_aim.compiled_writer(aim, model, data)(model, data.qpos)
    assert model.wrap_prm.tobytes() == by_numpy.tobytes()


def _numpy_aims(monkeypatch) -> list[int]:
    """Count DriveAim.write calls (the NumPy aim) from now on."""
    calls = [0]
    write = DriveAim.write

    def counting(self, model, qpos):
        calls[0] += 1
        write(self, model, qpos)

    monkeypatch.setattr(DriveAim, "write", counting)
    return calls


def test_a_trial_is_the_same_to_the_bit_with_and_without_the_compiled_aim(monkeypatch):
    # the Python steps (the compiled ones aim in C whatever the writer)
    scenario = builtin("straight", 3, 3).replace(duration_s=4.0, seed=3)
    fast = Trial(scenario, compiled_window=False)
    fast.advance(scenario.duration_s)
    monkeypatch.setattr(compiled_aim, "compiled_writer", lambda *args: None)
    calls = _numpy_aims(monkeypatch)
    slow = Trial(scenario, compiled_window=False)
    assert slow.world.motors._aim_writer is None  # NumPy aims this one
    slow.advance(scenario.duration_s)
    assert calls[0] >= round(scenario.duration_s / scenario.cosim_step_s)  # every step
    assert fast.world.data.qpos.tobytes() == slow.world.data.qpos.tobytes()
    assert fast.world.data.qvel.tobytes() == slow.world.data.qvel.tobytes()


@pytest.mark.parametrize("compiled", [True, False])
def test_a_run_away_spin_stops_the_trial_naming_the_module(monkeypatch, compiled):
    # the Python steps, aimed in C or in NumPy (the compiled steps: test_compiled_window)
    if not compiled:
        monkeypatch.setattr(compiled_aim, "compiled_writer", lambda *args: None)
    calls = _numpy_aims(monkeypatch)
    trial = Trial(builtin("straight", 2, 2).replace(duration_s=2.0), compiled_window=False)
    trial.advance(0.2)
    assert (calls[0] > 0) != compiled  # the aim asked for, and no other
    aim = trial.world.motors.aim
    trial.world.data.qpos[aim.yaw_qpos[3]] = 3.0e5  # a spin no module makes in a day
    with pytest.raises(Divergence) as err:
        trial.advance(1.0)
    assert err.value.module_id == 4
    assert "past the drive aim's +-100000 rad" in str(err.value)


def test_a_copied_drive_aims_its_own_model():
    """The compiled writer holds pointers into one model and data: a copy of the drive
    aims with NumPy (the same bits), and the writer refuses another model."""
    trial = Trial(builtin("straight", 2, 2).replace(duration_s=1.0))
    motors = trial.world.motors
    assert motors._aim_writer is not None
    twin = copy.deepcopy(motors)
    assert twin._aim_writer is None and twin.model is not motors.model
    qpos = trial.world.data.qpos.copy()
    qpos[motors.aim.yaw_qpos] += 0.3
    before = motors.model.wrap_prm.copy()
    twin.aim.write(twin.model, qpos)
    assert motors.model.wrap_prm.tobytes() == before.tobytes()  # the original untouched
    with pytest.raises(RuntimeError, match="another model"):
        motors._aim_writer(twin.model, qpos)


@pytest.mark.parametrize("level", ["planar", "contact"])
def test_c_headings_equal_portable_atan2_to_the_bit(level):
    trial = Trial(builtin("straight", 3, 3).replace(fidelity=level, duration_s=1.0))
    world = trial.world
    assert world._headings is not None
    rng = np.random.default_rng(7)
    for _ in range(20):  # random frames, with the axes' edges (0, +-pi/2, pi, -0.0)
        xmat = rng.normal(size=world.data.xmat.shape)
        picked = world._bodies[:4]
        xmat[picked, 0] = [0.0, -0.0, 1.0, -1.0]
        xmat[picked, 3] = [1.0, 0.0, -0.0, 0.0]
        world.data.xmat[...] = xmat
        mats = world.data.xmat[world._bodies]
        expected = pm.atan2_array(mats[:, 3], mats[:, 0])
        assert world.module_heading_rad().tobytes() == expected.tobytes()


def test_c_headings_equal_portable_atan2_for_nan_and_inf_too():
    """Diverged frames (NaN, inf) give the same NaN in C, in atan2_array and in atan2."""
    trial = Trial(builtin("straight", 2, 2).replace(duration_s=1.0))
    world = trial.world
    specials = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0]
    pairs = [(a, b) for a in specials for b in specials][: 4 * (len(specials) ** 2 // 4)]
    for start in range(0, len(pairs), 4):
        chunk = pairs[start : start + 4]
        world.data.xmat[world._bodies, 3] = [a for a, _ in chunk]
        world.data.xmat[world._bodies, 0] = [b for _, b in chunk]
        scalar = np.array([pm.atan2(a, b) for a, b in chunk])
        array = pm.atan2_array([a for a, _ in chunk], [b for _, b in chunk])
        assert world.module_heading_rad().tobytes() == scalar.tobytes() == array.tobytes()


def test_a_copied_world_aims_its_own_model_in_c_again():
    trial = Trial(builtin("straight", 2, 2).replace(duration_s=1.0))
    twin = copy.deepcopy(trial.world)
    assert twin.motors._aim_writer is not None  # in C, not NumPy from now on
    before = trial.world.model.wrap_prm.copy()
    twin.data.qpos[twin.motors.aim.yaw_qpos] += 0.3
    twin.motors.aim_now(twin.data)
    expected = twin.model.wrap_prm.copy()
    twin.motors.aim.write(twin.model, twin.data.qpos)  # NumPy's, the same bits
    assert twin.model.wrap_prm.tobytes() == expected.tobytes()
    assert trial.world.model.wrap_prm.tobytes() == before.tobytes()  # the original untouched


def test_a_copied_world_reads_its_own_headings():
    trial = Trial(builtin("straight", 2, 2).replace(duration_s=1.0))
    twin = copy.deepcopy(trial.world)
    twin.data.xmat[twin._bodies, 0] = 0.0  # every copy's module faces +y
    twin.data.xmat[twin._bodies, 3] = 1.0
    assert twin.module_heading_rad() == pytest.approx(np.full(4, np.pi / 2), abs=1e-15)
    assert np.all(np.abs(trial.world.module_heading_rad() - np.pi / 2) > 0.1)  # untouched

"""MotorDrive: the per-module writes equal the vectorised drive model, to the bit."""

import mujoco
import numpy as np
import pytest

from kilotwin.models.actuation import MotorDrive
from kilotwin.models.calibration import ModuleSetup
from kilotwin.models.drive import drag_vector, drive_twists, duty_fraction
from kilotwin.models.fidelity import get_fidelity
from kilotwin.models.kilobot import KilobotParams
from kilotwin.models.lattice import build_lattice, compile_model
from kilotwin.models.noise import NoiseParams


def _drive(fidelity: str, rows: int = 2, cols: int = 3):
    level = get_fidelity(fidelity)
    model, _ = compile_model(build_lattice(rows, cols, level))
    data = mujoco.MjData(model)
    kilobot = KilobotParams()
    drive_params = ModuleSetup(fidelity, kilobot=kilobot).drive_params()
    drive = MotorDrive(
        model, rows * cols, level, kilobot, drive_params, NoiseParams(), np.random.default_rng(4)
    )
    return model, data, drive, kilobot, drive_params


@pytest.mark.parametrize("fidelity", ["planar", "contact"])
def test_incremental_apply_equals_the_vectorised_drive_model(fidelity):
    model, data, drive, kilobot, params = _drive(fidelity)
    rng = np.random.default_rng(0)
    n = drive.n_modules
    duties = np.full((n, 2), 162.0)
    for step in range(40):  # a few modules change at a time, some switch off and on
        changed = rng.choice(n, size=int(rng.integers(1, 3)), replace=False)
        duties[changed] = rng.choice([0.0, 120.0, 162.0, 205.0, 255.0], size=(changed.size, 2))
        drive.apply(data, duties, 0.1 * step)
        effective = drive.effective_duties(duties, 0.1 * step)
        s = duty_fraction(effective, params)
        want = drive_twists(s[:, 0], s[:, 1], kilobot, params)
        np.testing.assert_array_equal(data.ctrl[drive._drive_ids], want)
        vibrating = s.sum(axis=1) > 0
        drag = np.where(vibrating[:, None], drag_vector(params)[None, :], 0.0)
        np.testing.assert_array_equal(model.actuator_gainprm[drive._drive_ids, 0], drag)
        np.testing.assert_array_equal(model.actuator_biasprm[drive._drive_ids, 2], -drag)
        mu = np.where(vibrating, params.vibrating_friction, kilobot.floor_friction)
        if fidelity == "planar":
            want_loss = mu[:, None] * drive._friction_scale
            np.testing.assert_array_equal(model.dof_frictionloss[drive._dofs], want_loss)
        else:
            legs = model.geom_friction[drive._legs, 0]
            np.testing.assert_array_equal(legs, np.broadcast_to(mu[:, None], legs.shape))


def test_reset_cache_rewrites_every_module():
    model, data, drive, _, _ = _drive("planar")
    duties = np.full((drive.n_modules, 2), 162.0)
    drive.apply(data, duties, 0.0)
    written = data.ctrl.copy()
    data.ctrl[:] = 0.0  # e.g. a restored state with other controls
    drive.apply(data, duties, 0.0)
    assert not data.ctrl.any()  # unchanged duties: nothing written
    drive.reset_cache()
    drive.apply(data, duties, 0.0)
    np.testing.assert_array_equal(data.ctrl, written)

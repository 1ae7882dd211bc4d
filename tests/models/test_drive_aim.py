"""The planar drive's aim tendons: they point along each module's heading, every path."""

import mujoco
import numpy as np
import pytest

from kilotwin.models import drive_aim, names
from kilotwin.models.drive_aim import DriveAim
from kilotwin.models.lattice import build_lattice, compile_model


def _turned(rows: int, cols: int, heading_rad: float, seed: int):
    """A compiled planar lattice, every hinge turned by a random angle, the drive aimed."""
    model, _ = compile_model(build_lattice(rows, cols, "planar", heading_rad=heading_rad))
    data = mujoco.MjData(model)
    aim = DriveAim.from_model(model, rows * cols)
    rng = np.random.default_rng(seed)
    data.qpos[aim.yaw_qpos] = rng.uniform(-40.0, 40.0, rows * cols)  # many turns, both ways
    aim.write(model, data.qpos)
    mujoco.mj_forward(model, data)
    return model, data, aim


@pytest.mark.parametrize(("rows", "cols", "heading_rad"), [(1, 1, 0.0), (3, 3, 0.7), (4, 5, -2.9)])
def test_the_drive_pushes_along_each_modules_forward_axis(rows, cols, heading_rad):
    model, data, aim = _turned(rows, cols, heading_rad, seed=rows)
    forward = data.xmat[[model.body(names.module_body(m + 1)).id for m in range(rows * cols)]]
    for m in range(rows * cols):
        x_axis = forward[m].reshape(3, 3)[:2, 0]  # the module's forward axis in the world
        fwd = model.actuator(f"m{m + 1}/drive_fwd").id
        lat = model.actuator(f"m{m + 1}/drive_lat").id
        dofs = slice(3 * m, 3 * m + 2)  # its x and y slides (world axes)
        moment = np.zeros((model.nu, model.nv))
        mujoco.mju_sparse2dense(
            moment, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
            data.moment_colind,
        )  # fmt: skip
        # the moment on each slide is the drive direction along that slide's world axis
        # (the slides are world x and y to the XML's 7-8 digits, not exactly)
        slides = data.xaxis[[model.joint(f"m{m + 1}/x").id, model.joint(f"m{m + 1}/y").id], :2]
        left = np.array([-x_axis[1], x_axis[0]])
        np.testing.assert_allclose(moment[fwd, dofs], slides @ x_axis, atol=1e-12)
        np.testing.assert_allclose(moment[lat, dofs], slides @ left, atol=1e-12)
        np.testing.assert_allclose(slides, np.eye(2), atol=1e-6)
        assert moment[fwd, 3 * m + 2] == moment[lat, 3 * m + 2] == 0.0  # no yaw from it
        others = np.delete(moment[[fwd, lat]], np.s_[3 * m : 3 * m + 3], axis=1)
        assert not others.any()  # each module's drive moves only that module


def test_the_float_and_array_paths_give_the_same_bits(monkeypatch):
    model, data, aim = _turned(3, 3, 0.4, seed=7)
    monkeypatch.setattr(drive_aim, "_SCALAR_MODULES", 0)  # arrays
    array = aim.coefficients(data.qpos)
    monkeypatch.setattr(drive_aim, "_SCALAR_MODULES", 100)  # the per-float loop
    scalar = aim.coefficients(data.qpos)
    for a, b in zip(array, scalar, strict=True):
        assert a.tobytes() == b.tobytes()


def test_start_headings_come_from_the_body_frames():
    model, _ = compile_model(build_lattice(2, 2, "planar", heading_rad=1.0))
    aim = DriveAim.from_model(model, 4)
    # the frame's quaternion as the XML keeps it (about 7 digits): the heading MuJoCo turns
    np.testing.assert_allclose(aim.cos0, np.cos(1.0), atol=1e-6)
    np.testing.assert_allclose(aim.sin0, np.sin(1.0), atol=1e-6)
    np.testing.assert_allclose(aim.cos0**2 + aim.sin0**2, 1.0, atol=1e-15)


def _site_drive(spec):
    """The drive as it was before the aim tendons: forward and lateral on the drive site."""
    for act in spec.actuators:
        axis = act.name.rsplit("_", 1)[-1]
        if axis in ("fwd", "lat"):
            act.trntype = mujoco.mjtTrn.mjTRN_SITE
            act.target = act.name.split("/")[0] + "/drive"
            act.gear = [1, 0, 0, 0, 0, 0] if axis == "fwd" else [0, 1, 0, 0, 0, 0]
    return spec


@pytest.mark.parametrize("heading_rad", [0.0, 0.7, 2.5])
def test_the_aim_tendons_push_as_the_site_transmission_did(heading_rad):
    """3 s of a 3 x 3 with random drive inputs: the two agree to rounding at any heading
    (the coefficients use the slides' world axes as MuJoCo computes them)."""
    runs = []
    for site in (True, False):
        spec = build_lattice(3, 3, "planar", heading_rad=heading_rad)
        model, _ = compile_model(_site_drive(spec) if site else spec)
        data = mujoco.MjData(model)
        aim = None if site else DriveAim.from_model(model, 9)
        rng = np.random.default_rng(5)
        model.actuator_gainprm[:, 0] = 0.5
        model.actuator_biasprm[:, 2] = -0.5
        for _ in range(30):
            data.ctrl[:] = rng.uniform(-0.01, 0.01, model.nu)
            for _ in range(10):
                if aim is not None:
                    aim.write(model, data.qpos)
                mujoco.mj_step(model, data)
        runs.append(data.qpos.copy())
    assert np.abs(runs[0]).max() > 0.005  # it moved
    np.testing.assert_allclose(runs[1], runs[0], rtol=0, atol=1e-12)


def test_a_hinge_past_the_portable_range_is_named():
    model, data, aim = _turned(2, 2, 0.0, seed=1)
    data.qpos[aim.yaw_qpos[2]] = 2.0e5
    with pytest.raises(drive_aim.HeadingOutOfRange) as err:
        aim.write(model, data.qpos)
    assert err.value.module_index == 2 and "2e+05 rad" in str(err.value)


def test_a_model_without_a_modules_parts_is_named_not_indexed_from_the_end():
    # 2 modules asked of a 1-module model: module 2's hinge is missing (mj_name2id's -1)
    model, _ = compile_model(build_lattice(1, 1, "planar"))
    with pytest.raises(KeyError, match="model has no joint named 'm2/yaw'"):
        DriveAim.from_model(model, 2)

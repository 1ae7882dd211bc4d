"""compile_model compiles equal XML once per process and hands out independent copies."""

import mujoco
import numpy as np

from kilotwin.models import lattice
from kilotwin.models.lattice import build_lattice, compile_model

COMPILE_FRESH = mujoco.MjModel.from_xml_string  # before the model_compiles fixture counts it


def test_equal_xml_compiles_once_and_each_call_gets_its_own_copy(model_compiles):
    compile_fresh = COMPILE_FRESH
    calls = model_compiles
    a, xml_a = compile_model(build_lattice(2, 3, "planar"))
    b, xml_b = compile_model(build_lattice(2, 3, "planar"))
    assert xml_a == xml_b and len(calls) == 1
    assert a is not b
    fresh = compile_fresh(xml_a)
    for field in ("body_pos", "geom_size", "actuator_gainprm", "tendon_stiffness", "opt"):
        if field == "opt":
            assert a.opt.timestep == fresh.opt.timestep
            continue
        np.testing.assert_array_equal(getattr(a, field), getattr(fresh, field))
    a.actuator_gainprm[:, 0] = 123.0  # MotorDrive writes its module's gains like this
    c, _ = compile_model(build_lattice(2, 3, "planar"))
    assert len(calls) == 1
    np.testing.assert_array_equal(c.actuator_gainprm, fresh.actuator_gainprm)
    np.testing.assert_array_equal(b.actuator_gainprm, fresh.actuator_gainprm)


def test_other_xml_compiles_and_the_cache_stays_bounded(monkeypatch, model_compiles):
    calls = model_compiles
    monkeypatch.setattr(lattice, "MODEL_CACHE_SIZE", 2)
    for n in (1, 2, 3, 1):  # 1x1 was dropped when 3x3 came in
        compile_model(build_lattice(n, n, "planar"))
    assert len(calls) == 4 and len(lattice._MODELS) == 2
    compile_model(build_lattice(1, 1, "planar"))  # now the most recent: no compile
    assert len(calls) == 4


def test_a_copied_model_steps_to_the_bit_of_a_fresh_one():
    spec = build_lattice(2, 2, "planar")
    xml = spec.to_xml()
    runs = []
    for model in (
        mujoco.MjModel.from_xml_string(xml),
        compile_model(spec)[0],
        compile_model(spec)[0],
    ):
        data = mujoco.MjData(model)
        data.ctrl[:] = np.linspace(0.1, 0.9, model.nu)
        mujoco.mj_step(model, data, 200)
        runs.append(data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])

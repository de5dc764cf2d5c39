"""Compiled CasADi functions: same numbers as the virtual machine, the disk cache, the
switch and the fallbacks."""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

import optcal.compiled as compiled_mod
from optcal.buffered import buffered
from optcal.compiled import compiled, compiled_for
from optcal.identify import Loss, touch_functions
from optcal.simulate import random_configurations
from optcal.sphere import sphere_jacobian


def _small_function(name="optcal_test_f"):
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0]) * p[0], x[1] * x[2] + p[1])
    return ca.Function(name, [x, p], [y, ca.densify(ca.jacobian(y, x))], ["x", "p"],
                       ["y", "J"])


def test_residual_jacobian_matches_the_virtual_machine(any_robot):
    """The LM path's res_jac_t compiled: the numbers of the CasADi virtual machine, and of
    the plain 4x4-free chain of optcal.sphere."""
    rng = np.random.default_rng(3)
    N, P = 50, len(any_robot.parameters())
    q = random_configurations(any_robot, N, rng)
    free = np.arange(0, P - 6, 2)  # every other parameter up to the base
    p0 = any_robot.parameters()
    scales, x = rng.uniform(0.5, 2.0, len(free)), 0.1 * rng.normal(size=len(free))
    c = rng.normal(size=(N, 3))
    fun = touch_functions(any_robot, free, scales, p0, Loss.SQUARED)["res_jac_t"]
    fast = compiled_for(fun, shared=(1,))
    if fast is None:
        pytest.skip("no C compiler here")
    assert compiled_for(fun, shared=(1,)) is fast  # kept per function
    r, J = fast(q, x, c)
    r_vm, J_vm = buffered(fun, N)(q, x, c)
    np.testing.assert_allclose(r, r_vm, rtol=0, atol=1e-10)
    np.testing.assert_allclose(J, J_vm.reshape(J.shape), rtol=0, atol=1e-10)
    p = p0.copy()
    p[free] += scales * x
    pos, J_all = sphere_jacobian(any_robot, q, p)
    np.testing.assert_allclose(r, pos - c, rtol=0, atol=1e-9)
    np.testing.assert_allclose(J, (J_all[:, :, free] * scales).reshape(N, -1), rtol=0,
                               atol=1e-9)
    assert np.max(np.abs(J)) > 1.0  # not a trivially zero Jacobian
    # the plate-pose variant: c = R(v) a + t, with (d r / d v)^T
    pose = touch_functions(any_robot, free, scales, p0, Loss.SQUARED)["pose_res_jac_t"]
    v, t, a = 0.1 * rng.normal(size=(N, 3)), rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    out = compiled_for(pose, shared=(1,))(q, x, v, t, a)
    out_vm = buffered(pose, N)(q, x, v, t, a)
    for o, o_vm in zip(out, out_vm, strict=True):
        np.testing.assert_allclose(o, o_vm.reshape(o.shape), rtol=0, atol=1e-10)


def test_cache_on_disk_is_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTCAL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled_mod, "_LOADED", {})
    fun = _small_function()
    first = compiled(fun, shared=(1,))
    if first is None:
        pytest.skip("no C compiler here")
    libs = list(tmp_path.glob("optcal_test_f_*.so"))
    assert len(libs) == 1 and not list(tmp_path.glob(".build-*"))  # atomic: no leftovers
    stamp = libs[0].stat().st_mtime_ns
    monkeypatch.setattr(compiled_mod, "_LOADED", {})
    second = compiled(fun, shared=(1,))
    assert second is not None and libs[0].stat().st_mtime_ns == stamp  # loaded, not rebuilt
    x = np.array([[0.3, 2.0, -1.0], [1.0, 0.5, 4.0]])
    p = np.array([2.0, 0.25])
    y, J = second(x, p)
    np.testing.assert_allclose(y, [[2 * np.sin(0.3), -1.75], [2 * np.sin(1.0), 2.25]],
                               atol=1e-15)
    # column-major 2 x 3 Jacobian per row: d y0/dx0, d y1/dx0, d y0/dx1, ...
    np.testing.assert_allclose(J[0], [2 * np.cos(0.3), 0, 0, -1.0, 0, 2.0], atol=1e-15)
    only_y = second(x, p, outputs=[0])
    assert len(only_y) == 1 and np.array_equal(only_y[0], y)


def test_switched_off_by_the_environment(monkeypatch):
    monkeypatch.setenv("OPTCAL_JIT", "0")
    assert compiled(_small_function()) is None
    assert compiled_for(_small_function()) is None


def test_failing_compiler_falls_back(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("OPTCAL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled_mod, "_LOADED", {})
    monkeypatch.setattr(compiled_mod, "compiler", lambda: "/bin/false")
    with caplog.at_level(logging.WARNING, logger="optcal.compiled"):
        assert compiled(_small_function("optcal_test_g")) is None
    assert "failed" in caplog.text and not list(tmp_path.glob("*.so"))
    monkeypatch.setattr(compiled_mod, "_LOADED", {})
    monkeypatch.setattr(compiled_mod, "compiler", lambda: None)
    assert compiled(_small_function("optcal_test_h")) is None


def test_bad_inputs_are_refused():
    fun = compiled(_small_function())
    if fun is None:
        pytest.skip("no C compiler here")
    with pytest.raises(ValueError, match="input 1"):
        fun(np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="input 0"):
        fun(np.zeros((2, 4)), np.zeros(2))

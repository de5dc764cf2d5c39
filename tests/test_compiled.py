"""Compiled CasADi functions: same numbers as the virtual machine, the disk cache, the
switch and the fallbacks."""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

import optcal.model.compiled as compiled_mod
from optcal.model.buffered import buffered
from optcal.model.compiled import compiled, compiled_for
from optcal.model.kinematics import model_for
from optcal.simulate import random_configurations


def _small_function(name="optcal_test_f"):
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0]) * p[0], x[1] * x[2] + p[1])
    return ca.Function(name, [x, p], [y, ca.densify(ca.jacobian(y, x))], ["x", "p"],
                       ["y", "J"])


def test_sphere_jacobian_matches_the_virtual_machine(any_robot):
    """The sphere Jacobian compiled (one library per joint structure, the parameters an
    input): the numbers of the CasADi virtual machine and of the mapped 4x4 chain."""
    rng = np.random.default_rng(3)
    N = 50
    q = random_configurations(any_robot, N, rng)
    model = model_for(any_robot)
    p = any_robot.parameters() + 1e-3 * rng.normal(size=model.n_params)
    fast = compiled_for(model.sphere_jac_t, shared=(1,))
    assert fast is not None, "a C compiler is needed (apt-get install gcc)"
    assert compiled_for(model.sphere_jac_t, shared=(1,)) is fast  # kept per function
    pos, JT = fast(q, p)
    pos_vm, JT_vm = buffered(model.sphere_jac_t, N)(q, p)
    np.testing.assert_allclose(pos, pos_vm, rtol=0, atol=1e-10)
    np.testing.assert_allclose(JT, JT_vm.reshape(JT.shape), rtol=0, atol=1e-10)
    ev = model.evaluate_all(q, p)  # the 4x4 chain, mapped in the virtual machine
    np.testing.assert_allclose(pos, ev["pos"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(JT.reshape(N, 3, -1), ev["Jp"], rtol=0, atol=1e-9)
    assert np.max(np.abs(JT)) > 1.0  # not a trivially zero Jacobian
    # another robot of the same structure is served by the same library
    other = p + 0.01 * rng.normal(size=p.size)
    np.testing.assert_allclose(fast(q, other)[0], model.position(q, other), atol=1e-9)


def test_a_library_that_fails_to_load_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTCAL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled_mod, "_LOADED", {})
    fun = _small_function("optcal_test_k")
    key = compiled_mod.cache_key(compiled_mod.source_of(fun), compiled_mod.compiler())
    lib = tmp_path / f"optcal_test_k_{key}.so"
    lib.write_bytes(b"not a shared object")  # left truncated by a killed process, say
    again = compiled(fun)
    assert again is not None and lib.stat().st_size > 100
    np.testing.assert_allclose(again(np.array([[0.3, 2.0, -1.0]]), np.array([2.0, 0.25]))[0],
                               [[2 * np.sin(0.3), -1.75]], atol=1e-15)


def test_the_cache_key_names_the_compiler_and_the_machine(monkeypatch):
    source = compiled_mod.source_of(_small_function())
    key = compiled_mod.cache_key(source, "/usr/bin/cc")
    assert key == compiled_mod.cache_key(source, "/usr/bin/cc")
    monkeypatch.setattr(compiled_mod, "compiler_version", lambda cc: "cc 99.0")
    assert compiled_mod.cache_key(source, "/usr/bin/cc") != key
    monkeypatch.setattr(compiled_mod.platform, "machine", lambda: "riscv128")
    assert compiled_mod.cache_key(source, "/usr/bin/cc") != key


def test_cache_on_disk_is_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("OPTCAL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled_mod, "_LOADED", {})
    fun = _small_function()
    first = compiled(fun, shared=(1,))
    assert first is not None, "a C compiler is needed (apt-get install gcc)"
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
    with caplog.at_level(logging.WARNING, logger="optcal.model.compiled"):
        assert compiled(_small_function("optcal_test_g")) is None
    assert "failed" in caplog.text and not list(tmp_path.glob("*.so"))
    monkeypatch.setattr(compiled_mod, "_LOADED", {})
    monkeypatch.setattr(compiled_mod, "compiler", lambda: None)
    assert compiled(_small_function("optcal_test_h")) is None


def test_bad_inputs_are_refused():
    fun = compiled(_small_function())
    assert fun is not None, "a C compiler is needed (apt-get install gcc)"
    with pytest.raises(ValueError, match="input 1"):
        fun(np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="input 0"):
        fun(np.zeros((2, 4)), np.zeros(2))

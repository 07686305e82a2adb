"""The compiled-code cache loads only libraries no other user could have placed or changed."""

from __future__ import annotations

import os
import stat
import tempfile

import casadi as ca
import pytest

import workbench.compiled as comp
from tests.helpers import needs_compiler


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """The cache's one-time state reset, the temporary folder under tmp_path."""
    monkeypatch.setattr(comp, "_fallback", [])
    monkeypatch.setattr(comp, "_warned_cache", [])
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    return tmp_path


def _square() -> ca.Function:
    x = ca.SX.sym("x")
    return ca.Function("square_it", [x], [x * x])


@needs_compiler
def test_a_planted_fallback_folder_is_not_used(fresh, monkeypatch, capsys):
    """The cache folder cannot be made (under a file): the fallback in $TMPDIR is one of
    this user's with mode 0700, and one another user made writable for all is passed over
    for a private folder; a library planted in it is never loaded."""
    (fresh / "file").write_text("")
    monkeypatch.setenv("WORKBENCH_CACHE", str(fresh / "file" / "cache"))
    planted = fresh / "tmp" / f"workbench-cache-{os.getuid()}"
    planted.mkdir()
    os.chmod(planted, 0o777)
    f = comp.compiled(_square())
    assert float(f(3.0)) == 9.0
    used = comp._fallback[0]
    assert used != planted and stat.S_IMODE(os.stat(used).st_mode) == 0o700
    assert list(planted.iterdir()) == []  # nothing written to, or loaded from, the planted folder
    assert "is not writable: compiled code goes to" in capsys.readouterr().err


@needs_compiler
def test_the_fallback_is_made_private_when_it_is_not_there(fresh, monkeypatch):
    (fresh / "file").write_text("")
    monkeypatch.setenv("WORKBENCH_CACHE", str(fresh / "file" / "cache"))
    comp.compiled(_square())
    made = fresh / "tmp" / f"workbench-cache-{os.getuid()}"
    assert comp._fallback[0] == made and stat.S_IMODE(os.stat(made).st_mode) == 0o700


@needs_compiler
def test_a_library_others_can_write_is_built_again_not_loaded(fresh, monkeypatch):
    """A cached library made group- or world-writable (or in such a folder) is not loaded:
    it is compiled again and replaced by this user's own."""
    cache = fresh / "cache"
    monkeypatch.setenv("WORKBENCH_CACHE", str(cache))
    comp.compiled(_square(), key="k")
    library = cache / "square_it-k.so"
    assert comp._trusted(library) and comp.cached("square_it", "k") is not None
    os.chmod(library, 0o666)
    assert not comp._trusted(library) and comp.cached("square_it", "k") is None
    library.write_bytes(b"not a library")  # what a stranger put there
    os.chmod(library, 0o666)
    assert float(comp.compiled(_square(), key="k")(4.0)) == 16.0  # rebuilt, not loaded
    assert comp._trusted(library)
    os.chmod(cache, 0o777)  # a folder anyone can write: neither used nor trusted
    assert not comp._trusted(library)
    assert comp._writable(cache) != cache


@pytest.mark.skipif(os.getuid() != 0, reason="making a file of another user's needs root")
def test_a_library_of_another_user_is_not_trusted(tmp_path):
    library = tmp_path / "x.so"
    library.write_bytes(b"")
    os.chmod(tmp_path, 0o755)
    assert comp._trusted(library)
    os.chown(library, 65534, 65534)
    assert not comp._trusted(library)


@needs_compiler
def test_a_first_compile_says_so_and_a_cached_one_is_found_without_generating_code(fresh, monkeypatch, capsys):
    """One line on stderr while a library compiles; the second time the key (from the
    Function's serialization) finds the library and no C code is generated."""
    monkeypatch.setenv("WORKBENCH_CACHE", str(fresh / "cache"))
    assert float(comp.compiled(_square())(3.0)) == 9.0
    assert capsys.readouterr().err.strip().splitlines() == ["workbench: compiling square_it (first run; cached after)"]

    def no_codegen(*args, **kwargs):
        raise AssertionError("C code generated for a cached library")

    monkeypatch.setattr(ca, "CodeGenerator", no_codegen)
    assert float(comp.compiled(_square())(5.0)) == 25.0  # a Function built again, the same key
    assert capsys.readouterr().err == ""
    assert comp.function_key(_square()) != comp.function_key(_square(), "other")


@needs_compiler
def test_a_loop_compiled_before_is_loaded_without_building_its_mapaccum(fresh, monkeypatch):
    """A new process (an empty loop table) finds the chunk's library by the step's
    serialization: the mapaccum (0.15 s for the SCARA's control loop) is not built again."""
    import numpy as np

    from workbench.ocp import stepping

    monkeypatch.setenv("WORKBENCH_CACHE", str(fresh / "cache"))
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    step = ca.Function("halving_step", [x, u], [0.5 * x + u, x])
    monkeypatch.setattr(stepping, "_LOOPS", {})
    first = stepping.run_chunked(step, np.array([1.0]), np.ones((4, 1)), compiled=True)
    np.testing.assert_array_equal(first.ravel(), [1.0, 1.5, 1.75, 1.875])  # x_k logged, x_k+1 = x_k / 2 + 1

    def no_mapaccum(*args, **kwargs):
        raise AssertionError("the mapaccum built again for a cached library")

    monkeypatch.setattr(stepping, "_LOOPS", {})
    monkeypatch.setattr(ca.Function, "mapaccum", no_mapaccum)
    again = stepping.run_chunked(step, np.array([1.0]), np.ones((4, 1)), compiled=True)
    np.testing.assert_array_equal(again, first)

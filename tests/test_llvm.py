"""LLVM provisioning: a too-old or missing libLLVM gives an ImportError that says what to install."""

import pytest

from mi_bandlimit import _llvm


@pytest.mark.parametrize("path, version", [
    ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", 19),
    ("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", 15),
    ("/usr/lib/llvm-17/lib/libLLVM.so", 17),
    ("/opt/venv/lib/libLLVM.so", 0),
])
def test_version_of_library_names(path, version):
    assert _llvm._version_of(path) == version


def test_candidates_are_new_enough_and_sorted():
    found = _llvm.candidates()
    assert all(v >= _llvm.MIN_VERSION for v, _ in found)
    assert [v for v, _ in found] == sorted((v for v, _ in found), reverse=True)


def test_loaded_llvm_is_new_enough():
    _llvm.check_loaded()                      # initialises the LLVM backend: libLLVM is mapped
    v = _llvm.loaded_version()
    assert v is not None, "no libLLVM mapped into the process after the LLVM backend started"
    assert v >= _llvm.MIN_VERSION


def test_too_old_llvm_raises_with_install_hint(monkeypatch):
    monkeypatch.setattr(_llvm, "loaded_version", lambda: 15)
    with pytest.raises(ImportError, match=r"(?s)libLLVM 15.*apt-get install libllvm19"):
        _llvm.check_loaded()


def test_missing_backend_raises_with_install_hint(monkeypatch):
    import drjit as dr
    monkeypatch.setattr(dr, "has_backend", lambda backend: False)
    with pytest.raises(ImportError, match="karellen-llvm-core"):
        _llvm.check_loaded()

"""jaxmorph.malloc: the mmap threshold that ``import jaxmorph`` sets, and when it leaves malloc alone."""

import ctypes
import pytest

from jaxmorph import malloc


def _glibc() -> bool:
    try:
        ctypes.CDLL(None).gnu_get_libc_version
    except (OSError, AttributeError):
        return False
    return True


def test_env_switches(monkeypatch):
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    monkeypatch.setenv("JAXMORPH_MMAP_THRESHOLD", "off")
    assert malloc.enable_default() is None
    monkeypatch.setenv("JAXMORPH_MMAP_THRESHOLD", "-5")
    assert malloc.enable_default() is None
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "131072")  # the process's own glibc setting wins
    monkeypatch.setenv("JAXMORPH_MMAP_THRESHOLD", str(2**20))
    assert malloc.enable_default() is None


@pytest.mark.skipif(not _glibc(), reason="glibc's mallopt only")
def test_threshold_is_set(monkeypatch):
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    monkeypatch.setenv("JAXMORPH_MMAP_THRESHOLD", str(2**20))
    assert malloc.enable_default() == 2**20
    monkeypatch.delenv("JAXMORPH_MMAP_THRESHOLD")
    assert malloc.enable_default() == malloc.DEFAULT_THRESHOLD

"""The model memo (tcopc_ros.core.model_cache): exact round trips, bad files ignored, off."""

from __future__ import annotations

import json

import pytest

from tcopc_ros.core import model_cache


@pytest.fixture
def folder(monkeypatch, tmp_path):
    monkeypatch.setenv("TCOPC_MODEL_CACHE", str(tmp_path))
    model_cache.clear_memory()
    yield tmp_path
    model_cache.clear_memory()


def test_values_round_trip_exactly(folder):
    value = {"a": [[0.1 + 0.2, 1e-300, -2.5e300]], "b": [1 / 3]}
    calls = []
    assert model_cache.cached("k", ["x", 1.0], lambda: calls.append(1) or value) == value
    model_cache.clear_memory()
    again = model_cache.cached("k", ["x", 1.0], lambda: calls.append(1) or {"other": 1})
    assert again == value and calls == [1]        # read back, to the bit (repr round trip)
    assert len(list(folder.glob("k-*.json"))) == 1


def test_a_different_key_is_another_entry(folder):
    assert model_cache.cached("k", [1.0], lambda: 1) == 1
    assert model_cache.cached("k", [2.0], lambda: 2) == 2
    assert model_cache.cached("j", [1.0], lambda: 3) == 3


@pytest.mark.parametrize("content", ["not json", "[]", '{"key": "other", "value": 1}',
                                     '{"value": 1}'])
def test_bad_or_foreign_files_are_recomputed(folder, content):
    model_cache.cached("k", ["x"], lambda: 5)
    (path,) = folder.glob("k-*.json")
    path.write_text(content)
    model_cache.clear_memory()
    assert model_cache.cached("k", ["x"], lambda: 7) == 7
    assert json.loads(path.read_text())["value"] == 7      # rewritten


def test_off_keeps_nothing_on_disk(monkeypatch, tmp_path):
    monkeypatch.setenv("TCOPC_MODEL_CACHE", "off")
    model_cache.clear_memory()
    assert model_cache.cache_folder() is None
    assert model_cache.cached("k", ["y"], lambda: 9) == 9
    assert model_cache.cached("k", ["y"], lambda: 10) == 9           # memory memo still
    model_cache.clear_memory()


def test_an_unwritable_folder_is_no_error(monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("TCOPC_MODEL_CACHE", str(blocker / "sub"))   # below a file
    model_cache.clear_memory()
    assert model_cache.cached("k", ["z"], lambda: 11) == 11
    model_cache.clear_memory()


def test_non_finite_values_stay_in_memory_only(folder):
    assert model_cache.cached("k", ["nan"], lambda: float("inf")) == float("inf")
    assert not list(folder.glob("k-*.json"))

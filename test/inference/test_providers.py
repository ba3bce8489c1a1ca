"""Execution providers by name, falling back to the CPU with a note."""

from __future__ import annotations

import pytest

from dsposer_ros.errors import ModelError
from dsposer_ros.inference.providers import CPU, create_session, resolve_providers
from dsposer_ros.resources import find_resource


def test_names_map_to_onnxruntime_providers_with_the_cpu_behind() -> None:
    gpu = ["CUDAExecutionProvider", "TensorrtExecutionProvider", CPU]
    assert resolve_providers("cuda", gpu) == (["CUDAExecutionProvider", CPU], None)
    assert resolve_providers("TensorrtExecutionProvider", gpu)[0][0] == "TensorrtExecutionProvider"
    assert resolve_providers("cpu", [CPU]) == ([CPU], None)


def test_a_missing_or_unknown_provider_falls_back_to_the_cpu_with_a_note() -> None:
    providers, note = resolve_providers("tensorrt", [CPU])
    assert providers == [CPU] and "not in this onnxruntime" in note and "using the CPU" in note
    providers, note = resolve_providers("tpu", [CPU])
    assert providers == [CPU] and "unknown execution provider 'tpu'" in note


def test_a_session_on_a_provider_this_machine_lacks_runs_on_the_cpu(tmp_path) -> None:
    notes: list[str] = []
    model = find_resource("models/hand_head_regressor/head_regressor.onnx")
    session = create_session(model, threads=1, provider="tensorrt", on_note=notes.append)
    assert session.get_providers() == [CPU]
    assert len(notes) == 1 and "tensorrt" in notes[0]
    (tmp_path / "bad.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="cannot load ONNX model"):
        create_session(tmp_path / "bad.onnx")

"""onnxruntime execution providers chosen by name, with CPU as the fallback (no torch, no rclpy).

    session = create_session(path, threads=2, provider="cuda", on_note=log.warning)

Names: cpu, cuda, tensorrt, openvino, coreml, directml (or onnxruntime's own provider names).
The pip wheel `onnxruntime` has only the CPU provider; `onnxruntime-gpu` adds CUDA / TensorRT.
A provider this onnxruntime does not have is not an error: the session runs on the CPU and
`on_note` gets one line saying so (nodes log it and put it on /diagnostics). An accelerator
provider is always followed by the CPU provider, so operators it lacks still run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Final

from dsposer_ros.errors import ModelError

PROVIDERS: Final[dict[str, str]] = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
    "openvino": "OpenVINOExecutionProvider",
    "coreml": "CoreMLExecutionProvider",
    "directml": "DmlExecutionProvider",
}
CPU: Final = PROVIDERS["cpu"]


def resolve_providers(
    requested: str, available: Sequence[str] | None = None
) -> tuple[list[str], str | None]:
    """(providers for InferenceSession, a note when falling back to the CPU, else None)."""
    if available is None:
        import onnxruntime as ort

        available = ort.get_available_providers()
    name = PROVIDERS.get(requested.strip().lower(), requested.strip())
    if name not in PROVIDERS.values():
        known = ", ".join(PROVIDERS)
        return [CPU], f"unknown execution provider {requested!r} (known: {known}); using the CPU"
    if name == CPU:
        return [CPU], None
    if name not in available:
        return [CPU], (
            f"execution provider {requested!r} ({name}) is not in this onnxruntime "
            f"(it has {', '.join(available)}); using the CPU"
        )
    return [name, CPU], None


def create_session(
    path: str | Path | bytes,
    threads: int = 2,
    provider: str = "cpu",
    on_note: Callable[[str], None] | None = None,
    spinning: bool = True,
) -> Any:
    """An onnxruntime InferenceSession of the model at ``path`` (or its bytes) on the chosen
    provider. spinning=False: worker threads sleep instead of busy-waiting between runs (on
    shared cores a spinning thread that loses its core stalls the next parallel section)."""
    import onnxruntime as ort

    providers, note = resolve_providers(provider)
    if note and on_note is not None:
        on_note(note)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    if not spinning:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    model = path if isinstance(path, bytes) else str(path)
    where = "<bytes>" if isinstance(path, bytes) else path
    try:
        return ort.InferenceSession(model, opts, providers=providers)
    except Exception as err:  # onnxruntime raises its own exception types
        raise ModelError(f"{where}: cannot load ONNX model ({err})") from err

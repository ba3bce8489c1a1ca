"""Start training from an exported ONNX graph's weights (fine-tuning the committed models).

Only the ONNX files and their JSON travel with the package (no torch checkpoints), so a user who
wants to continue training a committed model, or fine-tune it on their own data, starts from the
graph. torch.onnx.export keeps most parameters under their state_dict names; with constant folding
a Linear layer lowered to MatMul stores its weight transposed under an anonymous name
(`onnx::MatMul_N`), in the order the layers are traced, which is the state_dict order. Weights are
matched by name first, then the anonymous ones in order with the transposed shape; the caller must
then compare the torch model's outputs with the graph's (parity), since a wrong match of two
same-shaped weights would not be seen from shapes alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


class OnnxInitError(ValueError):
    """The graph's weights do not fit the model."""


def state_dict_from_onnx(model: torch.nn.Module, onnx_path: Path) -> dict[str, torch.Tensor]:
    """The model's state_dict filled from the graph's initializers (see the module docstring)."""
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(str(onnx_path)).graph
    named = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    anonymous = [named.pop(name) for name in list(named) if name.startswith("onnx::")]
    out, used = {}, 0
    for key, value in model.state_dict().items():
        want = tuple(value.shape)
        if key in named:
            array = named.pop(key)
            if array.shape != want:
                raise OnnxInitError(f"{onnx_path}: {key} is {array.shape}, the model wants {want}")
        else:
            if used >= len(anonymous) or anonymous[used].shape != want[::-1]:
                got = anonymous[used].shape if used < len(anonymous) else "nothing"
                raise OnnxInitError(f"{onnx_path}: no weight for {key} {want} (next anonymous "
                                    f"initializer: {got})")
            array = anonymous[used].T
            used += 1
        out[key] = torch.from_numpy(np.array(array, copy=True)).to(value.dtype)
    if used != len(anonymous):
        raise OnnxInitError(f"{onnx_path}: {len(anonymous) - used} anonymous weights left over; "
                            "the graph is not this model")
    return out

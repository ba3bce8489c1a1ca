"""Install-time converter: MediaPipe's hand .tflite models -> ONNX for onnxruntime.

Covers exactly the operator set of ``palm_detection_*.tflite`` and ``hand_landmark_*.tflite``
(MediaPipe 0.10.21): DEQUANTIZE (float16 weights), CONV_2D, DEPTHWISE_CONV_2D, PRELU, ADD,
MAX_POOL_2D, PAD, RESIZE_BILINEAR, RESHAPE, CONCATENATION, FULLY_CONNECTED, LOGISTIC, MEAN.
Any other operator raises ModelError (no silent partial graph).

The ONNX graph keeps TFLite's NHWC layout at its interface (input and outputs); inside, 4D
activations are laid out NCHW (one Transpose after the input, one before each reshape / flatten),
so onnxruntime keeps its blocked layout through the whole convolution stack. Needs the
``tflite`` flatbuffer package and ``onnx`` at install time only;
nothing at run time imports this module.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dsposer_ros.errors import ModelError

_OPSET = 17
_NHWC_TO_NCHW = [0, 3, 1, 2]
_NCHW_TO_NHWC = [0, 2, 3, 1]


def _same_pads(in_size: int, out_size: int, k: int, stride: int, dil: int) -> tuple[int, int]:
    eff = (k - 1) * dil + 1
    total = max((out_size - 1) * stride + eff - in_size, 0)
    return total // 2, total - total // 2


class _Builder:
    def __init__(self, tfl: Any, model: Any) -> None:
        import onnx.helper

        self.tfl = tfl
        self.model = model
        self.graph = model.Subgraphs(0)
        self.h = onnx.helper
        self.nodes: list[Any] = []
        self.inits: list[Any] = []
        self.consts: dict[int, np.ndarray] = {}
        self.counter = 0
        self.layout: dict[int, str] = {}  # activation tensor -> "nchw" or "nhwc"
        self.converted: set[str] = set()
        self.op_names = {
            v: k for k, v in vars(tfl.BuiltinOperator).items() if not k.startswith("_")
        }
        for i in range(self.graph.TensorsLength()):
            t = self.graph.Tensors(i)
            buf = self.model.Buffers(t.Buffer())
            data = buf.DataAsNumpy() if buf is not None else 0
            if isinstance(data, np.ndarray) and data.size > 0:
                self.consts[i] = self._decode(t, data)

    def _decode(self, t: Any, raw: np.ndarray) -> np.ndarray:
        tt = self.tfl.TensorType
        dtype = {
            tt.FLOAT32: np.float32,
            tt.FLOAT16: np.float16,
            tt.INT32: np.int32,
            tt.INT64: np.int64,
        }.get(t.Type())
        if dtype is None:
            raise ModelError(f"tensor {t.Name()!r}: unsupported constant type {t.Type()}")
        shape = [int(s) for s in t.ShapeAsNumpy()] if t.ShapeLength() else []
        return np.frombuffer(raw.tobytes(), dtype=dtype).reshape(shape)

    def shape(self, idx: int) -> list[int]:
        t = self.graph.Tensors(idx)
        return [int(s) for s in t.ShapeAsNumpy()] if t.ShapeLength() else []

    @staticmethod
    def name(idx: int) -> str:
        return f"t{idx}"

    def tmp(self) -> str:
        self.counter += 1
        return f"tmp{self.counter}"

    def const(self, arr: np.ndarray, name: str | None = None) -> str:
        from onnx import numpy_helper

        name = name or self.tmp()
        self.inits.append(numpy_helper.from_array(np.ascontiguousarray(arr), name))
        return name

    def const_input(self, idx: int) -> np.ndarray:
        if idx not in self.consts:
            raise ModelError(f"tensor {idx} was expected to be constant")
        return self.consts[idx]

    def node(self, op: str, ins: list[str], outs: list[str], **attrs: Any) -> None:
        self.nodes.append(self.h.make_node(op, ins, outs, **attrs))

    def activation(self, src: str, dst: str, fused: int) -> None:
        aft = self.tfl.ActivationFunctionType
        if fused == aft.NONE:
            self.node("Identity", [src], [dst])
        elif fused == aft.RELU:
            self.node("Relu", [src], [dst])
        elif fused == aft.RELU6:
            lo = self.const(np.array(0.0, np.float32))
            hi = self.const(np.array(6.0, np.float32))
            self.node("Clip", [src, lo, hi], [dst])
        else:
            raise ModelError(f"unsupported fused activation {fused}")

    def options(self, op: Any, cls: Any) -> Any:
        opt = cls()
        table = op.BuiltinOptions()
        if table is None:
            return None
        opt.Init(table.Bytes, table.Pos)
        return opt

    # ---- layout tracking: 4D activations live in NCHW; everything else as in TFLite ----
    def is_4d(self, idx: int) -> bool:
        return len(self.shape(idx)) == 4

    def as_nchw(self, idx: int) -> str:
        """ONNX name of activation ``idx`` in NCHW (inserting one cached Transpose if needed)."""
        if self.layout.get(idx, "nhwc") == "nchw":
            return self.name(idx)
        key = f"{self.name(idx)}_nchw"
        if key not in self.converted:
            self.node("Transpose", [self.name(idx)], [key], perm=_NHWC_TO_NCHW)
            self.converted.add(key)
        return key

    def as_nhwc(self, idx: int) -> str:
        """ONNX name of activation ``idx`` in TFLite's own layout."""
        if self.layout.get(idx, "nhwc") == "nhwc":
            return self.name(idx)
        key = f"{self.name(idx)}_nhwc"
        if key not in self.converted:
            self.node("Transpose", [self.name(idx)], [key], perm=_NCHW_TO_NHWC)
            self.converted.add(key)
        return key

    def const_nchw(self, arr: np.ndarray) -> str:
        """A constant broadcast against an NHWC tensor, re-laid for the NCHW one."""
        a = arr.astype(np.float32)
        if a.ndim == 4:
            a = a.transpose(0, 3, 1, 2)
        elif a.ndim == 3:
            a = a.transpose(2, 0, 1)
        elif a.ndim == 1:
            a = a.reshape(-1, 1, 1)
        return self.const(a)

    def spatial(self, ins0: int, out: str, outs0: int, op: str, rest: list[str], fused: int,
                **attrs: Any) -> None:
        t = self.tmp()
        self.node(op, [self.as_nchw(ins0), *rest], [t], **attrs)
        self.activation(t, out, fused)
        self.layout[outs0] = "nchw"

    def convert_op(self, op: Any) -> None:
        tfl = self.tfl
        code = self.model.OperatorCodes(op.OpcodeIndex())
        opcode = max(code.BuiltinCode(), code.DeprecatedBuiltinCode())
        kind = self.op_names.get(opcode, str(opcode))
        ins = [int(i) for i in op.InputsAsNumpy()]
        outs = [int(i) for i in op.OutputsAsNumpy()]
        out = self.name(outs[0])
        if kind == "DEQUANTIZE":
            self.consts[outs[0]] = self.const_input(ins[0]).astype(np.float32)
            return
        if kind in ("CONV_2D", "DEPTHWISE_CONV_2D"):
            depthwise = kind == "DEPTHWISE_CONV_2D"
            cls = tfl.DepthwiseConv2DOptions if depthwise else tfl.Conv2DOptions
            o = self.options(op, cls)
            w = self.const_input(ins[1]).astype(np.float32)
            in_shape, out_shape = self.shape(ins[0]), self.shape(outs[0])
            kh, kw = w.shape[1], w.shape[2]
            if depthwise:
                group = in_shape[3]
                w_onnx = w.transpose(3, 0, 1, 2)  # [1,H,W,C*m] -> [C*m,1,H,W]
            else:
                group = 1
                w_onnx = w.transpose(0, 3, 1, 2)  # OHWI -> OIHW
            sh, sw = o.StrideH(), o.StrideW()
            dh, dw = o.DilationHFactor(), o.DilationWFactor()
            if o.Padding() == tfl.Padding.SAME:
                ph = _same_pads(in_shape[1], out_shape[1], kh, sh, dh)
                pw = _same_pads(in_shape[2], out_shape[2], kw, sw, dw)
            else:
                ph, pw = (0, 0), (0, 0)
            rest = [self.const(w_onnx)]
            if len(ins) > 2 and ins[2] >= 0:
                rest.append(self.const(self.const_input(ins[2]).astype(np.float32)))
            self.spatial(ins[0], out, outs[0], "Conv", rest, o.FusedActivationFunction(),
                         kernel_shape=[kh, kw], strides=[sh, sw], dilations=[dh, dw],
                         pads=[ph[0], pw[0], ph[1], pw[1]], group=group)
        elif kind == "MAX_POOL_2D":
            o = self.options(op, tfl.Pool2DOptions)
            in_shape, out_shape = self.shape(ins[0]), self.shape(outs[0])
            kh, kw, sh, sw = o.FilterHeight(), o.FilterWidth(), o.StrideH(), o.StrideW()
            if o.Padding() == tfl.Padding.SAME:
                ph = _same_pads(in_shape[1], out_shape[1], kh, sh, 1)
                pw = _same_pads(in_shape[2], out_shape[2], kw, sw, 1)
            else:
                ph, pw = (0, 0), (0, 0)
            self.spatial(ins[0], out, outs[0], "MaxPool", [], o.FusedActivationFunction(),
                         kernel_shape=[kh, kw], strides=[sh, sw],
                         pads=[ph[0], pw[0], ph[1], pw[1]])
        elif kind == "RESIZE_BILINEAR":
            o = self.options(op, tfl.ResizeBilinearOptions)
            out_shape = self.shape(outs[0])
            if o is not None and o.AlignCorners():
                mode = "align_corners"
            elif o is not None and o.HalfPixelCenters():
                mode = "half_pixel"
            else:
                mode = "asymmetric"
            sizes = self.const(np.array([out_shape[0], out_shape[3], out_shape[1],
                                         out_shape[2]], np.int64))
            self.spatial(ins[0], out, outs[0], "Resize", ["", "", sizes], 0, mode="linear",
                         coordinate_transformation_mode=mode)
        elif kind in ("ADD", "PRELU"):
            four = self.is_4d(outs[0])
            names = []
            for i in ins:
                if i in self.consts:
                    c = self.consts[i]
                    names.append(self.const_nchw(c) if four else self.const(c.astype(np.float32)))
                else:
                    names.append(self.as_nchw(i) if four else self.as_nhwc(i))
            if kind == "PRELU":
                self.node("PRelu", names, [out])
            else:
                o = self.options(op, tfl.AddOptions)
                t = self.tmp()
                self.node("Add", names, [t])
                self.activation(t, out, o.FusedActivationFunction() if o else 0)
            self.layout[outs[0]] = "nchw" if four else "nhwc"
        elif kind == "PAD":
            pads = self.const_input(ins[1]).astype(np.int64)  # [rank, 2], NHWC order
            if self.is_4d(ins[0]):
                pads = pads[[0, 3, 1, 2]]
                x = self.as_nchw(ins[0])
                self.layout[outs[0]] = "nchw"
            else:
                x = self.as_nhwc(ins[0])
            p = self.const(np.concatenate([pads[:, 0], pads[:, 1]]))
            self.node("Pad", [x, p], [out], mode="constant")
        elif kind == "RESHAPE":
            shape = np.array(self.shape(outs[0]), np.int64)
            self.node("Reshape", [self.as_nhwc(ins[0]), self.const(shape)], [out])
        elif kind == "CONCATENATION":
            o = self.options(op, tfl.ConcatenationOptions)
            t = self.tmp()
            if all(self.is_4d(i) for i in ins) and not any(i in self.consts for i in ins):
                axis = o.Axis() % 4
                names = [self.as_nchw(i) for i in ins]
                axis = {0: 0, 1: 2, 2: 3, 3: 1}[axis]
                self.layout[outs[0]] = "nchw"
            else:
                axis = o.Axis()
                names = [self.operand(i) if i in self.consts else self.as_nhwc(i) for i in ins]
            self.node("Concat", names, [t], axis=axis)
            self.activation(t, out, o.FusedActivationFunction())
        elif kind == "FULLY_CONNECTED":
            o = self.options(op, tfl.FullyConnectedOptions)
            w = self.const_input(ins[1]).astype(np.float32)  # [out, in]
            flat = self.tmp()
            self.node("Reshape", [self.as_nhwc(ins[0]),
                                  self.const(np.array([-1, w.shape[1]], np.int64))], [flat])
            gemm_in = [flat, self.const(w)]
            if len(ins) > 2 and ins[2] >= 0:
                gemm_in.append(self.const(self.const_input(ins[2]).astype(np.float32)))
            g = self.tmp()
            self.node("Gemm", gemm_in, [g], transB=1)
            r = self.tmp()
            self.node("Reshape", [g, self.const(np.array(self.shape(outs[0]), np.int64))], [r])
            self.activation(r, out, o.FusedActivationFunction())
        elif kind == "LOGISTIC":
            self.node("Sigmoid", [self.name(ins[0])], [out])
            self.layout[outs[0]] = self.layout.get(ins[0], "nhwc")
        elif kind == "MEAN":
            o = self.options(op, tfl.ReducerOptions)
            keep = int(bool(o.KeepDims())) if o else 0
            axes = sorted(int(a) % 4 if self.is_4d(ins[0]) else int(a)
                          for a in self.const_input(ins[1]).reshape(-1))
            if self.is_4d(ins[0]) and (keep or axes == [1, 2]):
                x = self.as_nchw(ins[0])
                axes = [{0: 0, 1: 2, 2: 3, 3: 1}[a] for a in axes]
                if keep:
                    self.layout[outs[0]] = "nchw"
            else:
                x = self.as_nhwc(ins[0])
            self.node("ReduceMean", [x], [out], axes=axes, keepdims=keep)
        else:
            raise ModelError(f"tflite operator {kind} is not supported by this converter")

    def operand(self, idx: int) -> str:
        """Name of a tensor, materialising a constant (e.g. a dequantized weight) if needed."""
        if idx in self.consts:
            name = f"c{idx}"
            if not any(i.name == name for i in self.inits):
                self.const(self.consts[idx].astype(np.float32), name)
            return name
        return self.name(idx)

    def build(self, graph_name: str) -> Any:
        from onnx import TensorProto

        g = self.graph
        for i in range(g.OperatorsLength()):
            self.convert_op(g.Operators(i))
        inputs = []
        for i in range(g.InputsLength()):
            idx = int(g.Inputs(i))
            inputs.append(self.h.make_tensor_value_info(
                self.name(idx), TensorProto.FLOAT, self.shape(idx)))
        outputs = []
        for i in range(g.OutputsLength()):
            idx = int(g.Outputs(i))
            tname = g.Tensors(idx).Name().decode()
            self.node("Identity", [self.as_nhwc(idx)], [tname])
            outputs.append(self.h.make_tensor_value_info(
                tname, TensorProto.FLOAT, self.shape(idx)))
        graph = self.h.make_graph(self.nodes, graph_name, inputs, outputs, self.inits)
        model = self.h.make_model(graph, opset_imports=[self.h.make_opsetid("", _OPSET)],
                                  producer_name="dsposer_ros.detection.tflite_onnx")
        model.ir_version = 8
        return model


def convert_tflite_to_onnx(src: Path, dst: Path) -> Path:
    """Convert one MediaPipe hand .tflite model to an ONNX file; returns ``dst``."""
    try:
        import onnx
        import tflite
    except ImportError as exc:  # pragma: no cover - install-time dependency
        raise ModelError(f"converting {src} needs the 'tflite' and 'onnx' packages: {exc}") from exc
    src, dst = Path(src), Path(dst)
    try:
        buf = src.read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read {src}: {exc}") from exc
    model = tflite.Model.GetRootAsModel(buf, 0)
    if model.SubgraphsLength() != 1:
        raise ModelError(f"{src}: expected one subgraph, found {model.SubgraphsLength()}")
    onnx_model = _Builder(tflite, model).build(src.stem)
    onnx.checker.check_model(onnx_model)
    dst.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(onnx_model, str(dst))
    return dst

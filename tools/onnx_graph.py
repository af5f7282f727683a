"""A small helper for writing ONNX graphs node by node with `onnx.helper`.

Shared by `make_models.py` and `make_vit_random.py`, so both write the same opset and IR
version and name their tensors the same way.
"""
import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

# Opset 17 has LayerNormalization and reflect padding; IR version 8 is the one that goes
# with it, and every onnxruntime since 1.12 reads it.
OPSET = 17
IR_VERSION = 8


class GraphBuilder:
    """Collects nodes and initialisers; every op returns the name of its (first) output."""

    def __init__(self, name):
        self.name = name
        self.nodes = []
        self.initializers = []
        self._count = 0

    def _fresh(self, stem):
        self._count += 1
        return f"{stem}_{self._count}"

    def const(self, value, dtype=np.float32, name=None):
        array = np.asarray(value, dtype=dtype)
        name = name or self._fresh("c")
        self.initializers.append(numpy_helper.from_array(array, name))
        return name

    def ints(self, values):
        return self.const(values, dtype=np.int64)

    def op(self, op_type, *inputs, outputs=1, name=None, **attrs):
        out_names = [name] if (name and outputs == 1) else [
            self._fresh(op_type.lower()) for _ in range(outputs)]
        self.nodes.append(helper.make_node(
            op_type, list(inputs), out_names, name=self._fresh("n_" + op_type), **attrs))
        return out_names[0] if outputs == 1 else out_names

    def model(self, inputs, outputs, doc=""):
        graph = helper.make_graph(self.nodes, self.name, inputs, outputs, self.initializers)
        model = helper.make_model(
            graph,
            opset_imports=[helper.make_opsetid("", OPSET)],
            producer_name="reefscout-tools",
            doc_string=doc,
        )
        model.ir_version = IR_VERSION
        onnx.checker.check_model(model)
        return model


def image_input(name="pixel_values"):
    """[B, 3, H, W] float32 with every dimension but the channels dynamic."""
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", 3, "height", "width"])


def float_output(name, dims):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, dims)


def save(model, path):
    """Serialises deterministically (same graph, same bytes) via a temporary file + rename."""
    data = model.SerializeToString(deterministic=True)
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
    return len(data)

"""ONNX graph builders for the learned ECON stages, written with the `onnx` package alone.

Each builder takes a dict of numpy weights keyed by the parameter names that ECON's
checkpoints use (so the converters can feed a checkpoint's state dict straight in) and
returns an `onnx.ModelProto` with the fixed input/output names econ-learned expects:

| model                  | inputs                                             | outputs                     |
|------------------------|----------------------------------------------------|-----------------------------|
| pix2pixHD generator    | `input` f32 [1, 6, H, W]                            | `normal` f32 [1, 3, H, W]    |
| U²-Net-style segmenter | `input.1` f32 [1, 3, 320, 320]                      | 7 maps f32 [1, 1, 320, 320]  |
| Sapiens-style normals  | `input` f32 [1, 3, h, w]                            | `normal` f32 [1, 3, h', w']  |

The architecture of the pix2pixHD GlobalGenerator (ECON's `define_G(6, 3, 64, "global", 4, 9,
"instance")`): ReflectionPad(3) → Conv7 → IN → ReLU, n_down × [Conv3 s2 → IN → ReLU],
n_blocks × ResnetBlock(ReflPad1, Conv3, IN, ReLU, ReflPad1, Conv3, IN, + skip),
n_down × [ConvTranspose3 s2 p1 op1 → IN → ReLU], ReflectionPad(3) → Conv7 → Tanh.
Its `nn.Sequential` indices give the state-dict keys `model.{i}.weight/bias`.
"""

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17
IR_VERSION = 8


class GraphBuilder:
    """Accumulates nodes and initializers with unique names."""

    def __init__(self):
        self.nodes = []
        self.initializers = []
        self.counter = 0

    def fresh(self, stem):
        self.counter += 1
        return f"{stem}_{self.counter}"

    def const(self, name, array):
        self.initializers.append(numpy_helper.from_array(np.ascontiguousarray(array), name))
        return name

    def op(self, op_type, inputs, stem=None, n_outputs=1, outputs=None, **attrs):
        outs = outputs or [self.fresh(stem or op_type.lower()) for _ in range(n_outputs)]
        self.nodes.append(helper.make_node(op_type, inputs, outs, **attrs))
        return outs[0] if len(outs) == 1 else outs

    def model(self, inputs, outputs, name):
        graph = helper.make_graph(self.nodes, name, inputs, outputs, self.initializers)
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
        model.ir_version = IR_VERSION
        onnx.checker.check_model(model, full_check=False)
        return model


def _reflect_pad(g, x, pad):
    pads = g.const(g.fresh("pads"), np.array([0, 0, pad, pad, 0, 0, pad, pad], dtype=np.int64))
    return g.op("Pad", [x, pads], mode="reflect")


def _instance_norm(g, x, channels):
    scale = g.const(g.fresh("in_scale"), np.ones(channels, dtype=np.float32))
    bias = g.const(g.fresh("in_bias"), np.zeros(channels, dtype=np.float32))
    # PyTorch's InstanceNorm2d default eps.
    return g.op("InstanceNormalization", [x, scale, bias], epsilon=1e-5)


def _conv(g, x, weights, key, stride=1, pad=0):
    w = g.const(key + ".weight", weights[key + ".weight"].astype(np.float32))
    b = g.const(key + ".bias", weights[key + ".bias"].astype(np.float32))
    k = weights[key + ".weight"].shape[2]
    return g.op("Conv", [x, w, b], kernel_shape=[k, k], strides=[stride, stride], pads=[pad] * 4)


def pix2pixhd_keys(ngf=64, n_down=4, n_blocks=9, input_nc=6, output_nc=3):
    """(key, shape) of every parameter of the GlobalGenerator, in `nn.Sequential` order."""
    keys = []
    idx = 1
    keys.append((f"model.{idx}", (ngf, input_nc, 7, 7)))
    idx += 3
    for i in range(n_down):
        mult = 2**i
        keys.append((f"model.{idx}", (ngf * mult * 2, ngf * mult, 3, 3)))
        idx += 3
    width = ngf * 2**n_down
    for _ in range(n_blocks):
        keys.append((f"model.{idx}.conv_block.1", (width, width, 3, 3)))
        keys.append((f"model.{idx}.conv_block.5", (width, width, 3, 3)))
        idx += 1
    for i in range(n_down):
        mult = 2 ** (n_down - i)
        # ConvTranspose2d weight layout: (in, out, k, k).
        keys.append((f"model.{idx}", (ngf * mult, ngf * mult // 2, 3, 3)))
        idx += 3
    idx += 1  # ReflectionPad
    keys.append((f"model.{idx}", (output_nc, ngf, 7, 7)))
    return keys


def random_pix2pixhd_weights(rng, ngf=64, n_down=4, n_blocks=9):
    """pix2pixHD's init for conv weights, N(0, 0.02); biases small and random (not 0) so that
    tests exercise them."""
    weights = {}
    for key, shape in pix2pixhd_keys(ngf, n_down, n_blocks):
        weights[key + ".weight"] = rng.normal(0.0, 0.02, size=shape).astype(np.float32)
        # ConvTranspose2d biases have the *output* channel count, its weight's dim 1.
        n_bias = shape[1] if _is_transpose(key, n_down, n_blocks) else shape[0]
        weights[key + ".bias"] = rng.normal(0.0, 0.02, size=n_bias).astype(np.float32)
    return weights


def _is_transpose(key, n_down, n_blocks):
    first_up = 1 + 3 + 3 * n_down + n_blocks
    if ".conv_block." in key:
        return False
    idx = int(key.split(".")[1])
    return first_up <= idx < first_up + 3 * n_down


def pix2pixhd_generator(weights, height, width, ngf=64, n_down=4, n_blocks=9, name="pix2pixhd_global"):
    """The GlobalGenerator as ONNX: `input` [1,6,H,W] → `normal` [1,3,H,W] (tanh, not normalised)."""
    g = GraphBuilder()
    x = _reflect_pad(g, "input", 3)
    idx = 1
    x = _conv(g, x, weights, f"model.{idx}")
    x = g.op("Relu", [_instance_norm(g, x, ngf)])
    idx += 3
    for i in range(n_down):
        channels = ngf * 2 ** (i + 1)
        x = _conv(g, x, weights, f"model.{idx}", stride=2, pad=1)
        x = g.op("Relu", [_instance_norm(g, x, channels)])
        idx += 3
    channels = ngf * 2**n_down
    for _ in range(n_blocks):
        y = _reflect_pad(g, x, 1)
        y = _conv(g, y, weights, f"model.{idx}.conv_block.1")
        y = g.op("Relu", [_instance_norm(g, y, channels)])
        y = _reflect_pad(g, y, 1)
        y = _conv(g, y, weights, f"model.{idx}.conv_block.5")
        y = _instance_norm(g, y, channels)
        x = g.op("Add", [x, y])
        idx += 1
    for i in range(n_down):
        key = f"model.{idx}"
        w = g.const(key + ".weight", weights[key + ".weight"].astype(np.float32))
        b = g.const(key + ".bias", weights[key + ".bias"].astype(np.float32))
        channels = weights[key + ".weight"].shape[1]
        x = g.op("ConvTranspose", [x, w, b], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1],
                 output_padding=[1, 1])
        x = g.op("Relu", [_instance_norm(g, x, channels)])
        idx += 3
    x = _reflect_pad(g, x, 3)
    idx += 1
    x = _conv(g, x, weights, f"model.{idx}")
    g.op("Tanh", [x], outputs=["normal"])
    inputs = [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 6, height, width])]
    outputs = [helper.make_tensor_value_info("normal", TensorProto.FLOAT, [1, 3, height, width])]
    return g.model(inputs, outputs, name)


def tiny_segmenter(rng, side=320):
    """A U²-Net-signature model (rembg's u2net.onnx: `input.1` [1,3,320,320] → d0…d6
    [1,1,320,320], sigmoid maps, d0 the fused one). Weights: a brightness detector (sum of the
    normalised channels) plus a small random 3×3 conv, so the map follows the person."""
    g = GraphBuilder()
    w1 = np.zeros((4, 3, 3, 3), dtype=np.float32)
    w1[0, :, 1, 1] = 1.0
    w1[1:] = rng.normal(0.0, 0.1, size=(3, 3, 3, 3))
    b1 = np.array([2.0, 0.0, 0.0, 0.0], dtype=np.float32)
    x = g.op("Conv", ["input.1", g.const("conv1.weight", w1), g.const("conv1.bias", b1)],
             kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    x = g.op("Relu", [x])
    w2 = np.concatenate([np.full((1, 1, 3, 3), 0.4, dtype=np.float32),
                         rng.normal(0.0, 0.05, size=(1, 3, 3, 3)).astype(np.float32)], axis=1)
    x = g.op("Conv", [x, g.const("conv2.weight", w2), g.const("conv2.bias", np.array([-1.0], np.float32))],
             kernel_shape=[3, 3], pads=[1, 1, 1, 1])
    names = [f"d{i}" for i in range(7)]
    g.op("Sigmoid", [x], outputs=[names[0]])
    for i in range(1, 7):
        scale = g.const(f"side{i}.scale", np.array([1.0 - 0.1 * i], np.float32))
        g.op("Sigmoid", [g.op("Mul", [x, scale])], outputs=[names[i]])
    inputs = [helper.make_tensor_value_info("input.1", TensorProto.FLOAT, [1, 3, side, side])]
    outputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 1, side, side]) for n in names]
    return g.model(inputs, outputs, "tiny_u2net")


def tiny_front_normal_model(rng, height, width):
    """A Sapiens-signature normal model: `input` [1,3,h,w] (normalised RGB) → `normal`
    [1,3,h/2,w/2] (unnormalised normals at half resolution, as dense-prediction heads often
    are; the node resizes them back)."""
    g = GraphBuilder()
    w = rng.normal(0.0, 0.3, size=(3, 3, 3, 3)).astype(np.float32)
    w[:, :, 1, 1] += np.eye(3, dtype=np.float32)
    b = rng.normal(0.0, 0.1, size=3).astype(np.float32)
    x = g.op("Conv", ["input", g.const("head.weight", w), g.const("head.bias", b)],
             kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1], outputs=["normal"])
    inputs = [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 3, height, width])]
    outputs = [helper.make_tensor_value_info("normal", TensorProto.FLOAT, [1, 3, height // 2, width // 2])]
    return g.model(inputs, outputs, "tiny_front_normal")

"""ONNX graph builders for the learned ECON stages, written with the `onnx` package alone.

Each builder takes a dict of numpy weights keyed by the parameter names that ECON's
checkpoints use (so the converters can feed a checkpoint's state dict straight in) and
returns an `onnx.ModelProto` with the fixed input/output names econ-learned expects:

| model                  | inputs                                             | outputs                     |
|------------------------|----------------------------------------------------|-----------------------------|
| pix2pixHD generator    | `input` f32 [1, 6, H, W]                            | `normal` f32 [1, 3, H, W]    |
| U²-Net-style segmenter | `input.1` f32 [1, 3, 320, 320]                      | 7 maps f32 [1, 1, 320, 320]  |
| Sapiens-style normals  | `input` f32 [1, 3, h, w]                            | `normal` f32 [1, 3, h', w']  |
| IF-Nets+ (IFGeoNet)    | `depth_voxels`, `body_voxels` f32 [1, R, R, R], `points` f32 [1, N, 3] | `occupancy` f32 [1, N] |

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

    def model(self, inputs, outputs, name, opset=OPSET):
        graph = helper.make_graph(self.nodes, name, inputs, outputs, self.initializers)
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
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


# ---------------------------------------------------------------------------------------------
# IF-Nets+ (ECON's IFGeoNet, econ-reference §6.2)
#
# Two voxel grids in, occupancy at query points out:
#   `depth_voxels` f32 [1, R, R, R], `body_voxels` f32 [1, R, R, R] (both [k, i, j]: k = +Z,
#   i = image row down, j = +X), `points` f32 [1, N, 3] (x ↔ j, y ↔ i, z ↔ k in [−1, 1],
#   grid_sample with align_corners and border padding) → `occupancy` f32 [1, N] (no activation).
# Every Conv3d is 3×3×3 with replicate padding; each stage is conv → ReLU (→ conv → ReLU) →
# InstanceNorm3d (no affine), with a 2× max-pool between stages. The state-dict names are the
# module names of ECON's IFGeoNet (prefixed `netG.` in ifnet.ckpt).

IFNET_OPSET = 20  # GridSample on 5-D inputs


def _ifnet_model(g, resolution, name):
    """The IF-Nets+ signature every IF-Nets+-shaped model shares: `depth_voxels` and
    `body_voxels` [1, r, r, r], `points` [1, N, 3] in, `occupancy` [1, N] out."""
    r = resolution
    inputs = [
        helper.make_tensor_value_info("depth_voxels", TensorProto.FLOAT, [1, r, r, r]),
        helper.make_tensor_value_info("body_voxels", TensorProto.FLOAT, [1, r, r, r]),
        helper.make_tensor_value_info("points", TensorProto.FLOAT, [1, "n_points", 3]),
    ]
    outputs = [helper.make_tensor_value_info("occupancy", TensorProto.FLOAT, [1, "n_points"])]
    return g.model(inputs, outputs, name, opset=IFNET_OPSET)


def ifnet_widths(scale=1.0):
    """Channel widths of IFGeoNet, optionally scaled down (≥ 1 channel each) for test models."""
    full = {"partial": 16, "body": 4, "fusion": 32, "c0": 32, "c1": 64, "c2": 128, "c3": 128, "c4": 128,
            "hidden": 256}
    return {k: max(1, int(round(v * scale))) for k, v in full.items()}


def ifnet_keys(widths):
    """(module name, weight shape, has bias) of every parameter of IFGeoNet."""
    w = widths
    conv = lambda o, i: (o, i, 3, 3, 3)  # noqa: E731
    keys = [
        ("conv_in_partial", conv(w["partial"], 1), True),
        ("conv_in_smpl", conv(w["body"], 1), True),
        ("SA.conv", conv(w["body"], w["body"]), True),
        ("SA.attention", conv(w["body"], w["body"]), False),
        ("conv_0_fusion", conv(w["fusion"], w["partial"] + w["body"]), True),
        ("conv_0_1_fusion", conv(w["fusion"], w["fusion"]), True),
        ("conv_0", conv(w["c0"], w["fusion"]), True),
        ("conv_0_1", conv(w["c0"], w["c0"]), True),
        ("conv_1", conv(w["c1"], w["c0"]), True),
        ("conv_1_1", conv(w["c1"], w["c1"]), True),
        ("conv_2", conv(w["c2"], w["c1"]), True),
        ("conv_2_1", conv(w["c2"], w["c2"]), True),
        ("conv_3", conv(w["c3"], w["c2"]), True),
        ("conv_3_1", conv(w["c3"], w["c3"]), True),
        ("conv_4", conv(w["c4"], w["c3"]), True),
        ("conv_4_1", conv(w["c4"], w["c4"]), True),
    ]
    n_features = 1 + w["fusion"] + w["c0"] + w["c1"] + w["c2"] + w["c3"] + w["c4"] + 3
    h = w["hidden"]
    keys += [
        ("fc_0", (2 * h, n_features, 1), True),
        ("fc_1", (h, 2 * h, 1), True),
        ("fc_2", (h, h, 1), True),
        ("fc_out", (1, h, 1), True),
    ]
    return keys


def random_ifnet_weights(rng, widths, out_bias=None):
    """PyTorch's default Conv init (uniform ±1/√fan_in for weights and biases). ECON zero-
    initialises the attention conv; here it is random too so that tests exercise it.
    `out_bias` overrides fc_out's bias (0.5 puts a random field's mean near the iso level)."""
    weights = {}
    for key, shape, has_bias in ifnet_keys(widths):
        bound = 1.0 / np.sqrt(np.prod(shape[1:]))
        weights[key + ".weight"] = rng.uniform(-bound, bound, size=shape).astype(np.float32)
        if has_bias:
            weights[key + ".bias"] = rng.uniform(-bound, bound, size=shape[0]).astype(np.float32)
    if out_bias is not None:
        weights["fc_out.bias"] = np.array([out_bias], dtype=np.float32)
    return weights


def ifnet_widths_of(weights):
    """The widths a state dict was trained with (read from its weight shapes)."""
    return {
        "partial": weights["conv_in_partial.weight"].shape[0], "body": weights["conv_in_smpl.weight"].shape[0],
        "fusion": weights["conv_0_fusion.weight"].shape[0], "c0": weights["conv_0.weight"].shape[0],
        "c1": weights["conv_1.weight"].shape[0], "c2": weights["conv_2.weight"].shape[0],
        "c3": weights["conv_3.weight"].shape[0], "c4": weights["conv_4.weight"].shape[0],
        "hidden": weights["fc_1.weight"].shape[0],
    }


def _conv3d(g, x, weights, key):
    """Conv3d 3×3×3, padding 1 replicate (ONNX: edge pad, then a valid conv)."""
    pads = g.const(g.fresh("pads"), np.array([0, 0, 1, 1, 1, 0, 0, 1, 1, 1], dtype=np.int64))
    x = g.op("Pad", [x, pads], mode="edge")
    inputs = [x, g.const(key + ".weight", weights[key + ".weight"].astype(np.float32))]
    if key + ".bias" in weights:
        inputs.append(g.const(key + ".bias", weights[key + ".bias"].astype(np.float32)))
    return g.op("Conv", inputs, kernel_shape=[3, 3, 3])


def _instance_norm_nd(g, x, channels):
    scale = g.const(g.fresh("in_scale"), np.ones(channels, dtype=np.float32))
    bias = g.const(g.fresh("in_bias"), np.zeros(channels, dtype=np.float32))
    return g.op("InstanceNormalization", [x, scale, bias], epsilon=1e-5)


def _max_pool(g, x):
    return g.op("MaxPool", [x], kernel_shape=[2, 2, 2], strides=[2, 2, 2])


def _sample(g, x, grid, channels):
    """grid_sample(align_corners=True, border) at the query points → [1, C, N]."""
    y = g.op("GridSample", [x, grid], mode="linear", padding_mode="border", align_corners=1)
    shape = g.const(g.fresh("shape"), np.array([1, channels, -1], dtype=np.int64))
    return g.op("Reshape", [y, shape])


def ifnet(weights, resolution, name="econ_ifnet"):
    """IFGeoNet as ONNX (see the section comment above for the signature)."""
    w = ifnet_widths_of(weights)
    g = GraphBuilder()
    relu = lambda x: g.op("Relu", [x])  # noqa: E731
    unsqueeze_axis = g.const("axis_1", np.array([1], dtype=np.int64))
    depth = g.op("Unsqueeze", ["depth_voxels", unsqueeze_axis])  # [1, 1, D, H, W]
    body = g.op("Unsqueeze", ["body_voxels", unsqueeze_axis])
    grid_shape = g.const("grid_shape", np.array([1, 1, 1, -1, 3], dtype=np.int64))
    grid = g.op("Reshape", ["points", grid_shape])  # [1, 1, 1, N, 3]

    features = [_sample(g, depth, grid, 1)]
    partial = _max_pool(g, _instance_norm_nd(g, relu(_conv3d(g, depth, weights, "conv_in_partial")), w["partial"]))
    smpl = _max_pool(g, _instance_norm_nd(g, relu(_conv3d(g, body, weights, "conv_in_smpl")), w["body"]))
    attention = g.op("Sigmoid", [_conv3d(g, smpl, weights, "SA.attention")])
    smpl = g.op("Mul", [_conv3d(g, smpl, weights, "SA.conv"), attention])
    net = g.op("Concat", [partial, smpl], axis=1)
    net = relu(_conv3d(g, net, weights, "conv_0_fusion"))
    net = _instance_norm_nd(g, relu(_conv3d(g, net, weights, "conv_0_1_fusion")), w["fusion"])
    features.append(_sample(g, net, grid, w["fusion"]))
    for i, (a, b, width) in enumerate([("conv_0", "conv_0_1", "c0"), ("conv_1", "conv_1_1", "c1"),
                                       ("conv_2", "conv_2_1", "c2"), ("conv_3", "conv_3_1", "c3"),
                                       ("conv_4", "conv_4_1", "c4")]):
        if i > 0:
            net = _max_pool(g, net)
        net = relu(_conv3d(g, net, weights, a))
        net = _instance_norm_nd(g, relu(_conv3d(g, net, weights, b)), w[width])
        features.append(_sample(g, net, grid, w[width]))
    features.append(g.op("Transpose", ["points"], perm=[0, 2, 1]))  # [1, 3, N]
    x = g.op("Concat", features, axis=1)

    def fc(x, key):
        wk = g.const(key + ".weight", weights[key + ".weight"].astype(np.float32))
        bk = g.const(key + ".bias", weights[key + ".bias"].astype(np.float32))
        return g.op("Conv", [x, wk, bk], kernel_shape=[1])

    x = relu(fc(x, "fc_0"))
    x = relu(fc(x, "fc_1"))
    x = relu(fc(x, "fc_2"))
    x = fc(x, "fc_out")  # [1, 1, N]
    g.op("Squeeze", [x, unsqueeze_axis], outputs=["occupancy"])
    return _ifnet_model(g, resolution, name)


def sphere_occupancy_model(resolution, centre, radius, width):
    """An IF-Nets+-signature model whose occupancy is an analytic field of the query points:
    sigmoid((radius − ‖p − centre‖)/width) (p in grid_sample's frame), plus 0 × the mean of
    each voxel grid so that both inputs are used. Tests the query-point layout end to end."""
    g = GraphBuilder()
    diff = g.op("Sub", ["points", g.const("centre", np.array(centre, dtype=np.float32).reshape(1, 1, 3))])
    sq = g.op("ReduceSum", [g.op("Mul", [diff, diff]), g.const("axes_2", np.array([2], dtype=np.int64))],
              keepdims=0)
    dist = g.op("Sqrt", [sq])  # [1, N]
    z = g.op("Div", [g.op("Sub", [g.const("radius", np.array(radius, np.float32)), dist]),
                     g.const("width", np.array(width, np.float32))])
    occ = g.op("Sigmoid", [z])
    zero = g.const("zero", np.array(0.0, np.float32))
    for inp in ("depth_voxels", "body_voxels"):
        occ = g.op("Add", [occ, g.op("Mul", [g.op("ReduceMean", [inp], keepdims=0), zero])])
    g.op("Identity", [occ], outputs=["occupancy"])
    return _ifnet_model(g, resolution, "sphere_occupancy")


def body_occupancy_model(resolution):
    """An IF-Nets+-signature stand-in that returns the body occupancy itself, trilinearly
    sampled at the query points (grid_sample, align_corners, border) plus 0 × the depth voxels'
    mean: `complete.ifnet` with it yields the voxelised body's surface as the side mesh. Checks
    the frames of a whole ECON_IF graph without weights."""
    g = GraphBuilder()
    axis = g.const("axis_1", np.array([1], dtype=np.int64))
    body = g.op("Unsqueeze", ["body_voxels", axis])
    grid = g.op("Reshape", ["points", g.const("grid_shape", np.array([1, 1, 1, -1, 3], dtype=np.int64))])
    occ = _sample(g, body, grid, 1)  # [1, 1, N]
    occ = g.op("Squeeze", [occ, axis])
    zero = g.const("zero", np.array(0.0, np.float32))
    occ = g.op("Add", [occ, g.op("Mul", [g.op("ReduceMean", ["depth_voxels"], keepdims=0), zero])])
    g.op("Identity", [occ], outputs=["occupancy"])
    return _ifnet_model(g, resolution, "body_occupancy")

"""Converts ECON's checkpoints to the ONNX files econ-learned loads, with fixed names and shapes.

    python3 tools/onnx/convert_econ.py normal --ckpt data/ckpt/normal.ckpt --out-dir .econ/models
        → econ_normal_front.onnx, econ_normal_back.onnx: `input` [1,6,512,512] → `normal` [1,3,512,512]
    python3 tools/onnx/convert_econ.py normal --random --out-dir .econ/models/random
        → the same architecture with random weights (for timing without the weights)
    python3 tools/onnx/convert_econ.py ifnet --ckpt data/ckpt/ifnet.ckpt --out-dir .econ/models
        → econ_ifnet.onnx: `depth_voxels`, `body_voxels` [1,256,256,256] + `points` [1,N,3] → `occupancy` [1,N]
    python3 tools/onnx/convert_econ.py ifnet --random [--width-scale 0.25] --out-dir .econ/models/random
        → IF-Nets+ with random weights (fc_out bias 0.5, so the field crosses the iso level), optionally
          with every channel count scaled down (for end-to-end runs and timing without the weights)
    python3 tools/onnx/convert_econ.py ifnet --body-occupancy --out-dir .econ/models/standin
        → a stand-in of the same signature whose occupancy is the body voxels themselves (sampled at
          the query points): checks an ECON_IF graph's frames end to end without the weights

The architecture is built by tools/onnx/archs.py (our own definition of pix2pixHD's
GlobalGenerator, ECON §4.1; of IFGeoNet, §6.2). The checkpoint is read without PyTorch: a PyTorch zip checkpoint
is a pickle whose tensors live in separate zip members; `read_torch_checkpoint` rebuilds them
as numpy arrays. Key names follow ECON's `Normal` LightningModule: `netG.netF.model.{i}.*`
(front) and `netG.netB.model.{i}.*` (back); ECON's `IFGeo` LightningModule: `netG.<module>.*` with
IFGeoNet's module names (`conv_in_partial`, `SA.attention`, `fc_out`, …).

Needs: pip install numpy onnx
"""

import argparse
import os
import pickle
import sys
import zipfile

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
import archs  # noqa: E402

_DTYPES = {
    "FloatStorage": np.float32, "HalfStorage": np.float16, "DoubleStorage": np.float64,
    "LongStorage": np.int64, "IntStorage": np.int32, "ByteStorage": np.uint8, "BoolStorage": np.bool_,
    "BFloat16Storage": None,
}


class _Anything:
    """Stand-in for any class a checkpoint pickles besides tensors (configs, optimisers)."""

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        self.state = state

    def __call__(self, *args, **kwargs):
        return _Anything()


def read_torch_checkpoint(path):
    """The nested dict of a PyTorch zip checkpoint, tensors as numpy arrays (no torch needed)."""
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        pkl = next(n for n in names if n.endswith("data.pkl"))
        prefix = pkl[: -len("data.pkl")]

        def load_storage(key, storage_type):
            dtype = _DTYPES.get(storage_type)
            if dtype is None:
                raise ValueError(f"unsupported storage type {storage_type}")
            return np.frombuffer(archive.read(f"{prefix}data/{key}"), dtype=dtype)

        def rebuild_tensor(storage, offset, size, stride, *rest):
            itemsize = storage.dtype.itemsize
            if not size:
                return storage[offset:offset + 1].reshape(()).copy()
            return np.lib.stride_tricks.as_strided(
                storage[offset:], shape=tuple(size), strides=tuple(s * itemsize for s in stride)).copy()

        class Unpickler(pickle.Unpickler):
            def find_class(self, module, name):
                if module.startswith("torch") and name in ("_rebuild_tensor_v2", "_rebuild_tensor"):
                    return rebuild_tensor
                if module == "torch._utils" and name == "_rebuild_parameter":
                    return lambda data, *rest: data
                if module == "collections" and name == "OrderedDict":
                    import collections
                    return collections.OrderedDict
                if module.startswith("torch") and name.endswith("Storage"):
                    return name
                return _Anything

            def persistent_load(self, pid):
                # ('storage', storage_type, key, location, numel)
                storage_type = pid[1] if isinstance(pid[1], str) else getattr(pid[1], "__name__", str(pid[1]))
                return load_storage(pid[2], storage_type)

        with archive.open(pkl) as f:
            return Unpickler(f).load()


def sub_state_dict(state, prefix):
    return {k[len(prefix):]: np.asarray(v, dtype=np.float32) for k, v in state.items() if k.startswith(prefix)}


def convert_normal(args):
    os.makedirs(args.out_dir, exist_ok=True)
    if args.random:
        rng = np.random.default_rng(0)
        nets = {side: archs.random_pix2pixhd_weights(rng) for side in ("front", "back")}
    else:
        ckpt = read_torch_checkpoint(args.ckpt)
        state = ckpt.get("state_dict", ckpt)
        nets = {"front": sub_state_dict(state, "netG.netF."), "back": sub_state_dict(state, "netG.netB.")}
        for side, weights in nets.items():
            expected = {k + s for k, _ in archs.pix2pixhd_keys() for s in (".weight", ".bias")}
            missing = expected - set(weights)
            if missing:
                raise SystemExit(f"{args.ckpt}: {side} generator lacks {sorted(missing)[:5]}… (is this ECON's normal.ckpt?)")
    for side, weights in nets.items():
        model = archs.pix2pixhd_generator(weights, 512, 512, name=f"econ_normal_{side}")
        path = os.path.join(args.out_dir, f"econ_normal_{side}.onnx")
        archs.onnx.save(model, path)
        print(f"wrote {path} ({os.path.getsize(path) / 1e6:.1f} MB)")


def convert_ifnet(args):
    os.makedirs(args.out_dir, exist_ok=True)
    if args.body_occupancy:
        path = os.path.join(args.out_dir, "econ_ifnet.onnx")
        archs.onnx.save(archs.body_occupancy_model(args.resolution), path)
        print(f"wrote {path} (body-occupancy stand-in)")
        return
    if args.random:
        widths = archs.ifnet_widths(args.width_scale)
        weights = archs.random_ifnet_weights(np.random.default_rng(0), widths, out_bias=0.5)
    else:
        ckpt = read_torch_checkpoint(args.ckpt)
        state = ckpt.get("state_dict", ckpt)
        weights = sub_state_dict(state, "netG.")
        if "conv_in_partial.weight" not in weights:
            raise SystemExit(f"{args.ckpt}: no `netG.conv_in_partial.weight` (is this ECON's ifnet.ckpt?)")
        widths = archs.ifnet_widths_of(weights)
        expected = {k + ".weight" for k, _, _ in archs.ifnet_keys(widths)}
        expected |= {k + ".bias" for k, _, has_bias in archs.ifnet_keys(widths) if has_bias}
        missing = expected - set(weights)
        if missing:
            raise SystemExit(f"{args.ckpt}: IF-Nets+ lacks {sorted(missing)[:5]}… (is this ECON's ifnet.ckpt?)")
        for key, shape, _ in archs.ifnet_keys(widths):
            if tuple(weights[key + ".weight"].shape) != shape:
                raise SystemExit(f"{args.ckpt}: {key}.weight has shape {weights[key + '.weight'].shape}, expected {shape}")
    model = archs.ifnet(weights, args.resolution)
    path = os.path.join(args.out_dir, "econ_ifnet.onnx")
    archs.onnx.save(model, path)
    print(f"wrote {path} ({os.path.getsize(path) / 1e6:.1f} MB, widths {widths})")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    normal = sub.add_parser("normal", help="ECON's clothed-normal nets (normal.ckpt)")
    normal.add_argument("--ckpt", help="ECON's normal.ckpt")
    normal.add_argument("--random", action="store_true", help="random weights instead of a checkpoint")
    normal.add_argument("--out-dir", default=".econ/models")
    ifnet = sub.add_parser("ifnet", help="ECON's IF-Nets+ (ifnet.ckpt)")
    ifnet.add_argument("--ckpt", help="ECON's ifnet.ckpt")
    ifnet.add_argument("--random", action="store_true", help="random weights instead of a checkpoint")
    ifnet.add_argument("--width-scale", type=float, default=1.0, help="with --random: scale every channel count")
    ifnet.add_argument("--body-occupancy", action="store_true", help="a stand-in returning the body voxels")
    ifnet.add_argument("--resolution", type=int, default=256, help="voxel resolution R of the inputs (ECON: 256)")
    ifnet.add_argument("--out-dir", default=".econ/models")
    args = parser.parse_args()
    if not args.random and not args.ckpt and not getattr(args, "body_occupancy", False):
        parser.error("give --ckpt or --random")
    if args.what == "normal":
        convert_normal(args)
    elif args.what == "ifnet":
        convert_ifnet(args)


if __name__ == "__main__":
    main()

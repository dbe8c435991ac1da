"""Read PyTorch zip-pickle files (dicts of tensors, strings, scalars) without torch, using only zipfile, pickle and numpy."""
import pickle
import zipfile

import numpy as np

_STORAGE_DTYPES = {
    "DoubleStorage": np.float64,
    "FloatStorage": np.float32,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


class _StorageType:
    def __init__(self, name):
        self.dtype = _STORAGE_DTYPES[name]


def _rebuild_tensor_v2(storage, storage_offset, size, stride, *_unused):
    itemsize = storage.dtype.itemsize
    return np.lib.stride_tricks.as_strided(
        storage[storage_offset:],
        shape=tuple(size),
        strides=tuple(s * itemsize for s in stride),
    ).copy()


def load_pth(path):
    """Return the top-level object of a torch zip-pickle with tensors as numpy arrays."""
    with zipfile.ZipFile(path) as archive:
        pickle_names = [n for n in archive.namelist() if n.endswith("/data.pkl")]
        if len(pickle_names) != 1:
            raise ValueError(f"{path}: expected one data.pkl, found {pickle_names}")
        prefix = pickle_names[0][: -len("data.pkl")]

        class Unpickler(pickle.Unpickler):
            def find_class(self, module, name):
                if module == "torch._utils" and name == "_rebuild_tensor_v2":
                    return _rebuild_tensor_v2
                if module == "torch" and name in _STORAGE_DTYPES:
                    return _StorageType(name)
                if module == "collections" and name == "OrderedDict":
                    import collections

                    return collections.OrderedDict
                raise pickle.UnpicklingError(f"unsupported global {module}.{name}")

            def persistent_load(self, pid):
                kind, storage_type, key, _location, _numel = pid
                if kind != "storage":
                    raise pickle.UnpicklingError(f"unsupported persistent id {kind}")
                raw = archive.read(f"{prefix}data/{key}")
                return np.frombuffer(raw, dtype=storage_type.dtype)

        with archive.open(pickle_names[0]) as f:
            return Unpickler(f).load()

#!/usr/bin/env python3
"""Convert the mjrl DAPG Relocate expert pickle into a safetensors file funnel can read.

The DAPG policy (`relocate-v0.pickle` from aravindr93/hand_dapg, see
../shared/experts/README.md) is a pickled `mjrl.policies.gaussian_mlp.MLP` holding torch
tensors. This script reads it with the Python standard library only (no torch, no numpy): a
restricted unpickler resolves exactly the globals the file uses to small stand-ins defined here
and refuses everything else, and the legacy torch storages embedded as bytes are decoded by hand.

Usage:
    python3 scripts/mjrl_to_safetensors.py IN.pickle OUT.safetensors
    python3 scripts/mjrl_to_safetensors.py --print FILE   (FILE: the pickle or a converted file)

Output (all F32, weights in torch Linear layout [out, in]): w0 b0 w1 b1 w2 b2, in_shift,
in_scale, out_shift, out_scale, log_std; metadata: format = "mjrl-gaussian-mlp",
source_sha256, layer_sizes (JSON list), nonlinearity = "tanh", min_log_std.
The policy mean is `((tanh(W1 tanh(W0 h + b0) + b1)) W2 + b2) * out_scale + out_shift` with
`h = (obs - in_shift) / (in_scale + 1e-8)`.

The output is written to a temporary file next to OUT and renamed over it. Neither the pickle
nor the converted file may be committed into the project (write it under `.deps/` or a temp dir).
Errors (missing input, unexpected content) go to stderr with exit code 2.
"""

import collections
import hashlib
import io
import json
import math
import os
import pickle
import struct
import sys
import tempfile

FORMAT = "mjrl-gaussian-mlp"
TORCH_LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
TORCH_LEGACY_PROTOCOL = 1001


class FormatError(Exception):
    """The input is not the expected mjrl policy pickle (message says why)."""


# --------------------------------------------------------------------------------------------
# Decoded values


class Storage:
    """A flat torch storage: element kind ('f' or 'd'), element count, values once loaded."""

    def __init__(self, kind, size):
        self.kind = kind
        self.size = size
        self.values = None
        self.base = None  # (root Storage, offset) for a view
        self.offset = 0

    def get(self):
        if self.base is not None:
            root = self.base
            if root.values is None:
                raise FormatError("storage view on a storage without data")
            return root.values[self.offset : self.offset + self.size]
        if self.values is None:
            raise FormatError("storage without data")
        return self.values


class Tensor:
    """A dense row-major tensor of Python floats: `shape` (tuple) and flat `values` (list)."""

    def __init__(self, shape, values, source):
        self.shape = tuple(shape)
        self.values = values
        self.source = source  # "torch" or "numpy", for messages

    def numel(self):
        return _prod(self.shape)


def _prod(shape):
    n = 1
    for s in shape:
        n *= s
    return n


# --------------------------------------------------------------------------------------------
# Stand-ins for the classes and functions the pickle names


class _Module:
    """Base of the stand-ins for pickled Python objects (state arrives through BUILD)."""

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2:
            state, slots = state
            if slots:
                self.__dict__.update(slots)
        if not isinstance(state, dict):
            raise FormatError(f"{type(self).__name__}: unexpected pickled state")
        self.__dict__.update(state)


class MjrlMLP(_Module):
    """mjrl.policies.gaussian_mlp.MLP"""


class MjrlFCNetwork(_Module):
    """mjrl.utils.fc_network.FCNetwork"""


class TorchModuleList(_Module):
    """torch.nn.modules.container.ModuleList"""


class TorchLinear(_Module):
    """torch.nn.modules.linear.Linear"""


class _TorchBackend:
    """What torch.nn.backends.thnn._get_thnn_function_backend() returned (unused)."""


class _VariableFunctions:
    """torch._C._VariableFunctions: only attribute look-ups through `getattr` are allowed."""


class TorchFunction:
    """A named torch function such as tanh (the FCNetwork's nonlinearity)."""

    def __init__(self, name):
        self.name = name

    def __repr__(self):
        return f"torch.{self.name}"


def _get_thnn_function_backend():
    return _TorchBackend()


def _safe_getattr(obj, name, *default):
    if obj is _VariableFunctions and isinstance(name, str) and not default:
        return TorchFunction(name)
    raise FormatError(f"getattr({obj!r}, {name!r}) is not something this file should need")


def _rebuild_tensor_v2(storage, offset, size, stride, requires_grad=False, hooks=None, *rest):
    if not isinstance(storage, Storage):
        raise FormatError("_rebuild_tensor_v2 without a storage")
    size = tuple(int(s) for s in size)
    stride = tuple(int(s) for s in stride)
    if len(size) != len(stride):
        raise FormatError("tensor size and stride differ in rank")
    flat = storage.get()
    values = []
    total = _prod(size)
    if total:
        index = [0] * len(size)
        for _ in range(total):
            pos = offset + sum(i * s for i, s in zip(index, stride))
            if not 0 <= pos < len(flat):
                raise FormatError("tensor reaches outside its storage")
            values.append(flat[pos])
            for d in range(len(size) - 1, -1, -1):
                index[d] += 1
                if index[d] < size[d]:
                    break
                index[d] = 0
    return Tensor(size, values, "torch")


def _rebuild_parameter(data, requires_grad=True, hooks=None, *rest):
    if not isinstance(data, Tensor):
        raise FormatError("_rebuild_parameter without a tensor")
    return data


def _load_from_bytes(blob):
    if isinstance(blob, str):  # a Python 2 str read with encoding="latin1"
        blob = blob.encode("latin1")
    if not isinstance(blob, (bytes, bytearray)):
        raise FormatError("torch storage payload is not bytes")
    return _read_legacy_storage(bytes(blob))


# numpy -------------------------------------------------------------------------------------

_NUMPY_KINDS = {"f8": "d", "f4": "f", "i8": "q", "i4": "i", "u8": "Q", "u4": "I"}


class NumpyDType:
    def __init__(self, code):
        if code not in _NUMPY_KINDS:
            raise FormatError(f"unsupported numpy dtype {code!r}")
        self.code = code
        self.order = "<"

    def __setstate__(self, state):
        if not isinstance(state, tuple) or len(state) < 2:
            raise FormatError("unexpected numpy dtype state")
        order = state[1]
        if order == "=":
            order = "<" if sys.byteorder == "little" else ">"
        elif order == "|":  # byte order not applicable
            order = "<"
        if order not in ("<", ">"):
            raise FormatError(f"unexpected numpy byte order {order!r}")
        self.order = order

    def unpack(self, raw):
        kind = _NUMPY_KINDS[self.code]
        width = struct.calcsize(kind)
        if len(raw) % width:
            raise FormatError("numpy data is not a whole number of elements")
        return list(struct.unpack(f"{self.order}{len(raw) // width}{kind}", raw))


class NumpyNDArrayType:
    """numpy.ndarray as passed to _reconstruct."""


class NumpyArray:
    def __init__(self):
        self.tensor = None

    def __setstate__(self, state):
        if not isinstance(state, tuple) or len(state) != 5:
            raise FormatError("unexpected numpy array state")
        _version, shape, dtype, fortran, raw = state
        if not isinstance(dtype, NumpyDType):
            raise FormatError("numpy array without a dtype")
        if isinstance(raw, str):
            raw = raw.encode("latin1")
        if not isinstance(raw, (bytes, bytearray)):
            raise FormatError("numpy array data is not raw bytes (object array?)")
        shape = tuple(int(s) for s in shape)
        values = dtype.unpack(bytes(raw))
        if len(values) != _prod(shape):
            raise FormatError("numpy array data does not match its shape")
        if fortran and len(shape) > 1:
            raise FormatError("Fortran-ordered numpy arrays are not supported")
        self.tensor = Tensor(shape, values, "numpy")


def _numpy_reconstruct(subtype, shape, dtype_code):
    if subtype is not NumpyNDArrayType:
        raise FormatError("numpy _reconstruct of something other than ndarray")
    return NumpyArray()


def _numpy_dtype(code, align=False, copy=False):
    return NumpyDType(code)


def _numpy_scalar(dtype, raw=None):
    if not isinstance(dtype, NumpyDType):
        raise FormatError("numpy scalar without a dtype")
    if isinstance(raw, str):
        raw = raw.encode("latin1")
    values = dtype.unpack(raw)
    if len(values) != 1:
        raise FormatError("numpy scalar with more than one value")
    return values[0]


_OUTER_GLOBALS = {
    ("mjrl.policies.gaussian_mlp", "MLP"): MjrlMLP,
    ("mjrl.utils.fc_network", "FCNetwork"): MjrlFCNetwork,
    ("torch.nn.modules.container", "ModuleList"): TorchModuleList,
    ("torch.nn.modules.linear", "Linear"): TorchLinear,
    ("torch.nn.backends.thnn", "_get_thnn_function_backend"): _get_thnn_function_backend,
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("torch.storage", "_load_from_bytes"): _load_from_bytes,
    ("torch._C", "_VariableFunctions"): _VariableFunctions,
    ("builtins", "getattr"): _safe_getattr,
    ("numpy.core.multiarray", "_reconstruct"): _numpy_reconstruct,
    ("numpy.core.multiarray", "scalar"): _numpy_scalar,
    ("numpy", "ndarray"): NumpyNDArrayType,
    ("numpy", "dtype"): _numpy_dtype,
}
# numpy >= 2 writes numpy._core; accept it as the same thing.
for (_mod, _name), _value in list(_OUTER_GLOBALS.items()):
    if _mod.startswith("numpy.core."):
        _OUTER_GLOBALS[("numpy._core." + _mod[len("numpy.core.") :], _name)] = _value


class _PolicyUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        try:
            return _OUTER_GLOBALS[(module, name)]
        except KeyError:
            raise FormatError(f"unknown global {module}.{name}") from None

    def persistent_load(self, pid):
        raise FormatError(f"unexpected persistent id {pid!r} in the outer pickle")


# --------------------------------------------------------------------------------------------
# Legacy (pre-zip) torch storage serialisation

_STORAGE_KINDS = {"FloatStorage": "f", "DoubleStorage": "d"}


class _StorageType:
    def __init__(self, name):
        self.name = name
        self.kind = _STORAGE_KINDS[name]


class _StorageUnpickler(pickle.Unpickler):
    def __init__(self, stream):
        super().__init__(stream, encoding="latin1")
        self.storages = {}

    def find_class(self, module, name):
        if module == "torch" and name in _STORAGE_KINDS:
            return _StorageType(name)
        raise FormatError(f"unknown global {module}.{name} inside a torch storage")

    def persistent_load(self, pid):
        if not isinstance(pid, tuple) or len(pid) < 5 or pid[0] != "storage":
            raise FormatError(f"unexpected persistent id {pid!r} inside a torch storage")
        storage_type, key, _location, size = pid[1:5]
        view = pid[5] if len(pid) > 5 else None
        if not isinstance(storage_type, _StorageType):
            raise FormatError("torch storage without a storage type")
        root = self.storages.get(key)
        if root is None:
            root = Storage(storage_type.kind, int(size))
            self.storages[key] = root
        if view is None:
            return root
        _view_key, view_offset, view_size = view
        result = Storage(storage_type.kind, int(view_size))
        result.base = root
        result.offset = int(view_offset)
        return result


def _read_legacy_storage(blob):
    stream = io.BytesIO(blob)
    try:
        magic = pickle.Unpickler(stream).load()
        if magic != TORCH_LEGACY_MAGIC:
            raise FormatError("torch storage without the legacy magic number")
        protocol = pickle.Unpickler(stream).load()
        if protocol != TORCH_LEGACY_PROTOCOL:
            raise FormatError(f"torch storage protocol {protocol!r}, expected 1001")
        sys_info = _StorageUnpickler(stream).load()
        if not isinstance(sys_info, dict) or not sys_info.get("little_endian", False):
            raise FormatError("torch storage is not little-endian")
        reader = _StorageUnpickler(stream)
        result = reader.load()
        keys = _StorageUnpickler(stream).load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError) as err:
        raise FormatError(f"unreadable torch storage ({err})") from None
    if not isinstance(result, Storage) or not isinstance(keys, list):
        raise FormatError("torch storage payload has an unexpected layout")
    for key in keys:
        storage = reader.storages.get(key)
        if storage is None:
            raise FormatError(f"torch storage key {key!r} was never referenced")
        head = stream.read(8)
        if len(head) != 8:
            raise FormatError("torch storage data is truncated")
        (count,) = struct.unpack("<q", head)
        if count != storage.size:
            raise FormatError(f"torch storage holds {count} elements, expected {storage.size}")
        width = struct.calcsize(storage.kind)
        raw = stream.read(count * width)
        if len(raw) != count * width:
            raise FormatError("torch storage data is truncated")
        storage.values = list(struct.unpack(f"<{count}{storage.kind}", raw))
    if stream.read(1):
        raise FormatError("trailing bytes after a torch storage")
    if result.base is not None and result.offset + result.size > result.base.size:
        raise FormatError("torch storage view is out of range")
    return result


# --------------------------------------------------------------------------------------------
# Reading the policy


def _tensor(value, what):
    if isinstance(value, NumpyArray):
        value = value.tensor
    if not isinstance(value, Tensor):
        raise FormatError(f"{what} is not a tensor")
    return value


def _expect_shape(tensor, shape, what):
    if tensor.shape != tuple(shape):
        raise FormatError(f"{what} has shape {list(tensor.shape)}, expected {list(shape)}")


def _check_finite(tensor, what):
    for v in tensor.values:
        if not math.isfinite(v):
            raise FormatError(f"{what} holds a non-finite value")


def read_policy(path):
    """Returns (tensors: dict name -> Tensor, metadata: dict str -> str). Raises FormatError."""
    with open(path, "rb") as f:
        blob = f.read()
    try:
        policy = _PolicyUnpickler(io.BytesIO(blob), encoding="latin1").load()
    except FormatError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError,
            IndexError, KeyError, struct.error) as err:
        raise FormatError(f"not a readable pickle ({type(err).__name__}: {err})") from None
    if not isinstance(policy, MjrlMLP):
        raise FormatError("the pickle is not an mjrl.policies.gaussian_mlp.MLP")
    attrs = policy.__dict__
    for name in ("n", "m", "min_log_std", "log_std", "model"):
        if name not in attrs:
            raise FormatError(f"MLP has no attribute {name!r}")
    model = attrs["model"]
    if not isinstance(model, MjrlFCNetwork):
        raise FormatError("MLP.model is not an mjrl.utils.fc_network.FCNetwork")
    net = model.__dict__
    sizes = net.get("layer_sizes")
    if not isinstance(sizes, (tuple, list)) or len(sizes) != 4:
        raise FormatError(f"layer_sizes is {sizes!r}, expected 4 entries")
    if not all(isinstance(s, int) and s > 0 for s in sizes):
        raise FormatError(f"layer_sizes {sizes!r} are not positive integers")
    sizes = [int(s) for s in sizes]
    obs_dim, act_dim = int(attrs["n"]), int(attrs["m"])
    if sizes[0] != obs_dim or sizes[-1] != act_dim:
        raise FormatError(f"layer_sizes {sizes} do not match n={obs_dim}, m={act_dim}")
    nonlinearity = net.get("nonlinearity")
    if not isinstance(nonlinearity, TorchFunction) or nonlinearity.name != "tanh":
        raise FormatError(f"nonlinearity is {nonlinearity!r}, expected torch.tanh")
    min_log_std = attrs["min_log_std"]
    if isinstance(min_log_std, bool) or not isinstance(min_log_std, (int, float)):
        raise FormatError("min_log_std is not a number")

    # `_modules` holds the submodules; older torch kept them as attributes too.
    modules = net.get("_modules", {})
    fc = modules.get("fc_layers", net.get("fc_layers"))
    if not isinstance(fc, TorchModuleList):
        raise FormatError("FCNetwork.fc_layers is not a torch ModuleList")
    layers = fc.__dict__.get("_modules", {})
    if list(layers.keys()) != ["0", "1", "2"]:
        raise FormatError(f"fc_layers holds {list(layers.keys())}, expected 3 Linear layers")

    tensors = {}
    for i in range(3):
        layer = layers[str(i)]
        if not isinstance(layer, TorchLinear):
            raise FormatError(f"fc_layers[{i}] is not a torch Linear")
        params = layer.__dict__.get("_parameters", {})
        if "weight" not in params or "bias" not in params or params["bias"] is None:
            raise FormatError(f"fc_layers[{i}] lacks a weight or bias")
        w = _tensor(params["weight"], f"fc_layers[{i}].weight")
        b = _tensor(params["bias"], f"fc_layers[{i}].bias")
        _expect_shape(w, (sizes[i + 1], sizes[i]), f"fc_layers[{i}].weight")
        _expect_shape(b, (sizes[i + 1],), f"fc_layers[{i}].bias")
        tensors[f"w{i}"] = w
        tensors[f"b{i}"] = b

    # The input/output transforms: torch tensors on the FCNetwork, and (in the same values) the
    # numpy arrays of its `transformations` dict; take the tensors, else the arrays, and check
    # that both agree when both are there.
    transforms = net.get("transformations")
    if transforms is not None and not isinstance(transforms, dict):
        raise FormatError("FCNetwork.transformations is not a dict")
    for name, dim in (("in_shift", obs_dim), ("in_scale", obs_dim),
                      ("out_shift", act_dim), ("out_scale", act_dim)):
        primary = net.get(name)
        other = transforms.get(name) if transforms else None
        if primary is None:
            primary, other = other, None
        if primary is None:
            raise FormatError(f"FCNetwork has no {name}")
        t = _tensor(primary, name)
        if t.shape == (1, dim):
            t = Tensor((dim,), t.values, t.source)
        _expect_shape(t, (dim,), name)
        if other is not None:
            o = _tensor(other, f"transformations[{name!r}]")
            if o.numel() != dim:
                raise FormatError(f"transformations[{name!r}] has {o.numel()} values")
            for a, b in zip(t.values, o.values):
                if abs(a - b) > 1e-6 * max(1.0, abs(b)):
                    raise FormatError(f"{name} and transformations[{name!r}] disagree")
        tensors[name] = t

    log_std = _tensor(attrs["log_std"], "log_std")
    _expect_shape(log_std, (act_dim,), "log_std")
    tensors["log_std"] = log_std
    for name, t in tensors.items():
        _check_finite(t, name)

    metadata = {
        "format": FORMAT,
        "source_sha256": hashlib.sha256(blob).hexdigest(),
        "layer_sizes": json.dumps(sizes),
        "nonlinearity": "tanh",
        "min_log_std": repr(min_log_std),
    }
    return tensors, metadata


# --------------------------------------------------------------------------------------------
# safetensors

ORDER = ["w0", "b0", "w1", "b1", "w2", "b2", "in_shift", "in_scale", "out_shift", "out_scale",
         "log_std"]


def encode_safetensors(tensors, metadata):
    header = {"__metadata__": dict(metadata)}
    chunks = []
    offset = 0
    for name in ORDER:
        t = tensors[name]
        try:
            data = struct.pack(f"<{len(t.values)}f", *t.values)
        except OverflowError:
            raise FormatError(f"{name} holds a value outside the f32 range") from None
        header[name] = {"dtype": "F32", "shape": list(t.shape),
                        "data_offsets": [offset, offset + len(data)]}
        chunks.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(chunks)


def decode_safetensors(blob):
    """Returns (tensors, metadata) of an F32 safetensors file; raises FormatError."""
    if len(blob) < 8:
        raise FormatError("too short for safetensors")
    (n,) = struct.unpack("<Q", blob[:8])
    if n > len(blob) - 8 or n > 100_000_000:
        raise FormatError("safetensors header length is out of range")
    try:
        header = json.loads(blob[8 : 8 + n].decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise FormatError("safetensors header is not JSON") from None
    data = blob[8 + n :]
    metadata = header.pop("__metadata__", {})
    tensors = {}
    for name, info in header.items():
        if info.get("dtype") != "F32":
            raise FormatError(f"{name}: dtype {info.get('dtype')!r}, expected F32")
        start, end = info["data_offsets"]
        count = _prod(info["shape"])
        if end - start != 4 * count or end > len(data):
            raise FormatError(f"{name}: data offsets do not match its shape")
        tensors[name] = Tensor(info["shape"], list(struct.unpack(f"<{count}f", data[start:end])),
                               "safetensors")
    return tensors, metadata


def write_atomic(path, blob):
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp",
                               dir=directory)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


# --------------------------------------------------------------------------------------------
# Command line


def _fail(message):
    print(f"mjrl_to_safetensors: {message}", file=sys.stderr)
    sys.exit(2)


def _load(path):
    """Reads a pickle or (for --print) an already converted safetensors file."""
    try:
        with open(path, "rb") as f:
            head = f.read(9)
    except OSError as err:
        _fail(f"cannot read {path}: {err.strerror}")
    try:
        if len(head) == 9 and head[8:9] == b"{":
            with open(path, "rb") as f:
                return decode_safetensors(f.read())
        return read_policy(path)
    except FormatError as err:
        _fail(f"{path} is not an mjrl DAPG Gaussian-MLP policy pickle: {err}")
    except OSError as err:
        _fail(f"cannot read {path}: {err.strerror}")


def _print(path, tensors, metadata):
    print(path)
    for key in sorted(metadata):
        print(f"  meta {key} = {metadata[key]}")
    for name in ORDER:
        t = tensors.get(name)
        if t is None:
            print(f"  {name}: MISSING")
            continue
        head = ", ".join(f"{v:.6g}" for v in t.values[:4])
        lo, hi = min(t.values), max(t.values)
        print(f"  {name:9s} {str(list(t.shape)):9s} [{head}, ...]  min {lo:.4g} max {hi:.4g}")


def main(argv):
    args = argv[1:]
    if len(args) == 2 and args[0] == "--print":
        tensors, metadata = _load(args[1])
        _print(args[1], tensors, metadata)
        return 0
    if len(args) != 2 or args[0].startswith("-") or args[1].startswith("-"):
        print(__doc__.split("\n\n")[2], file=sys.stderr)
        return 2
    src, dst = args
    if not os.path.isfile(src):
        _fail(f"input {src} does not exist or is not a file")
    try:
        tensors, metadata = read_policy(src)
    except FormatError as err:
        _fail(f"{src} is not an mjrl DAPG Gaussian-MLP policy pickle: {err}")
    except OSError as err:
        _fail(f"cannot read {src}: {err.strerror}")
    blob = encode_safetensors(tensors, metadata)
    try:
        write_atomic(dst, blob)
    except OSError as err:
        _fail(f"cannot write {dst}: {err.strerror}")
    print(f"wrote {dst} ({len(blob)} bytes, layer sizes {metadata['layer_sizes']})",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

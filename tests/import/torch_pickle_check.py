#!/usr/bin/env python3
"""Reads a PyTorch state-dict checkpoint the way torch.load does, without torch.

Opens the ZIP container with zipfile and unpickles `<root>/data.pkl` with CPython's own
pickle module. Only the globals a state dict may name are resolved, to stand-ins:
collections.OrderedDict, torch._utils._rebuild_tensor_v2 and torch.<Type>Storage. Each
persistent storage id is checked against its `<root>/data/<key>` entry, and the entry's
byte count against the element count. Prints one JSON object: name -> [storage type, shape,
stride, offset].

The peer of tests/tests/import_pickle.rs, checking `yopo import --fixture x.pth`.
"""
import collections
import json
import pickle
import sys
import zipfile

ELEMENT_SIZE = {"FloatStorage": 4, "LongStorage": 8}

path = sys.argv[1]
archive = zipfile.ZipFile(path)
names = archive.namelist()
root = names[0].split("/")[0]
for entry in ("data.pkl", "version", "byteorder"):
    if f"{root}/{entry}" not in names:
        sys.exit(f"{path}: no {root}/{entry}")
if archive.read(f"{root}/byteorder") != b"little":
    sys.exit("byteorder is not little")


class Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            def rebuild(storage, offset, size, stride, requires_grad, hooks):
                assert requires_grad is False and len(hooks) == 0
                return [storage[0], list(size), list(stride), offset]
            return rebuild
        if module == "torch" and name in ELEMENT_SIZE:
            return name
        raise pickle.UnpicklingError(f"global {module}.{name} is not part of a state dict")

    def persistent_load(self, pid):
        tag, kind, key, location, numel = pid
        if tag != "storage" or location != "cpu":
            raise pickle.UnpicklingError(f"unexpected persistent id {pid}")
        data = archive.read(f"{root}/data/{key}")
        if len(data) != numel * ELEMENT_SIZE[kind]:
            raise pickle.UnpicklingError(f"storage {key}: {len(data)} bytes for {numel} elements")
        return (kind, key, numel)


state = Unpickler(archive.open(f"{root}/data.pkl")).load()
if not isinstance(state, collections.OrderedDict):
    sys.exit(f"the pickle holds a {type(state)}, not an OrderedDict")
print(json.dumps(state))

#!/usr/bin/env python3
"""onnxruntime beside yopo: runs a model written by `yopo export-onnx` on frames yopo gives it.

Two modes, both on one thread (intra- and inter-op), CPU execution provider:

  run    --model M --frames F --out O
         Checks M with the onnx checker (full check: types and shapes inferred), runs every
         frame of F and writes the outputs to O.  The peer of tests/tests/onnx_onnxruntime.rs.

  serve  --model M --frames F [--int8]
         For `yopo bench-nn --compare-onnxruntime`: loads M (with --int8, first quantizes it
         with onnxruntime's own static quantizer, QDQ, int8 weights and activations, per-channel
         weights, calibrated on F), prints "ready", then answers each line "N" on stdin by
         running N inferences (cycling through the frames) and printing their wall time in
         seconds; the timing is interleaved with yopo's own by the caller.

F holds n frames, each 96*160 float32 depth values (row-major, in [0, 1]) followed by the
9*3*5 float32 observation map (NCHW), little-endian.  O holds n * 35*3*5 float32 (NCHW).
"""
import argparse
import os
import sys
import tempfile
import time

import numpy as np
import onnx
import onnxruntime as ort

H, W, OBS = 96, 160, (9, 3, 5)
PER_FRAME = H * W + OBS[0] * OBS[1] * OBS[2]


def frames(path):
    data = np.fromfile(path, dtype="<f4")
    if data.size == 0 or data.size % PER_FRAME:
        sys.exit(f"{path}: {data.size} values, not a whole number of {PER_FRAME}-value frames")
    out = []
    for f in data.reshape(-1, PER_FRAME):
        depth = f[: H * W].reshape(1, 1, H, W).copy()
        obs = f[H * W :].reshape(1, *OBS).copy()
        out.append({"depth": depth, "obs": obs})
    return out


def session(path):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def check_io(sess):
    ins = {i.name: list(i.shape) for i in sess.get_inputs()}
    want = {"depth": [1, 1, H, W], "obs": [1, *OBS]}
    if ins != want:
        sys.exit(f"inputs are {ins}, expected {want}")
    outs = sess.get_outputs()
    if len(outs) != 1 or list(outs[0].shape) != [1, 35, 3, 5]:
        sys.exit(f"outputs are {[(o.name, o.shape) for o in outs]}, expected one [1, 35, 3, 5]")
    return outs[0].name


def quantized(model_path, data, workdir):
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter(data)

        def get_next(self):
            return next(self.it, None)

    out = os.path.join(workdir, "int8.onnx")
    quantize_static(
        model_path,
        out,
        Reader(),
        quant_format=QuantFormat.QDQ,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        per_channel=True,
    )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=["run", "serve"])
    ap.add_argument("--model", required=True)
    ap.add_argument("--frames", required=True)
    ap.add_argument("--out")
    ap.add_argument("--int8", action="store_true")
    a = ap.parse_args()
    data = frames(a.frames)
    if a.mode == "run":
        onnx.checker.check_model(onnx.load(a.model), full_check=True)
        sess = session(a.model)
        name = check_io(sess)
        outs = [sess.run([name], f)[0].astype("<f4") for f in data]
        np.concatenate([o.reshape(-1) for o in outs]).tofile(a.out)
        print(f"onnxruntime {ort.__version__}: {len(data)} frames, output `{name}`")
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = quantized(a.model, data, tmp) if a.int8 else a.model
        sess = session(path)
        name = check_io(sess)
        sess.run([name], data[0])
        print(f"ready onnxruntime {ort.__version__}", flush=True)
        i = 0
        for line in sys.stdin:
            n = int(line)
            t0 = time.perf_counter()
            for _ in range(n):
                sess.run([name], data[i % len(data)])
                i += 1
            print(f"{time.perf_counter() - t0:.9f}", flush=True)


if __name__ == "__main__":
    main()

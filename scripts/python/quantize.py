#!/usr/bin/env python3
"""Quantise an fp32 ONNX model to int8 with ONNX Runtime's tools (run with .deps/venv/bin/python).

Calibration data: `--calib-npy FILE` (an array of inputs stacked on axis 0, for the model's first
input) or `--calib-random N --seed S` (uniform inputs in [lo, hi], for tests). Optionally runs
the int8 model on one input (`--run-input FILE.json` with {"shape": [...], "values": [...]}) and prints its first output as JSON, so a
caller can compare ONNX Runtime in Python with ONNX Runtime from Rust.
"""
import argparse
import json
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                      QuantType, quantize_dynamic, quantize_static)


class ArrayReader(CalibrationDataReader):
    """Feeds calibration inputs one at a time."""

    def __init__(self, name, batches):
        self.name = name
        self.it = iter(batches)

    def get_next(self):
        batch = next(self.it, None)
        return None if batch is None else {self.name: batch}


def input_shape(model, index=0):
    inp = model.graph.input[index]
    dims = [d.dim_value if d.dim_value > 0 else 1 for d in inp.type.tensor_type.shape.dim]
    return inp.name, dims


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("fp32")
    p.add_argument("int8")
    p.add_argument("--mode", choices=["static-qdq", "static-qoperator", "dynamic"], default="static-qdq")
    p.add_argument("--calib-npy")
    p.add_argument("--calib-random", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lo", type=float, default=-1.0)
    p.add_argument("--hi", type=float, default=1.0)
    p.add_argument("--per-channel", action="store_true")
    p.add_argument("--method", choices=["minmax", "entropy", "percentile"], default="minmax")
    p.add_argument("--run-input", help="JSON file {shape, values}: run the int8 model on it")
    a = p.parse_args()

    model = onnx.load(a.fp32)
    name, shape = input_shape(model)
    if a.mode == "dynamic":
        quantize_dynamic(a.fp32, a.int8, weight_type=QuantType.QInt8, per_channel=a.per_channel)
    else:
        if a.calib_npy:
            data = np.load(a.calib_npy).astype(np.float32)
            batches = [data[i:i + 1] for i in range(data.shape[0])]
        elif a.calib_random > 0:
            rng = np.random.default_rng(a.seed)
            batches = [rng.uniform(a.lo, a.hi, size=shape).astype(np.float32) for _ in range(a.calib_random)]
        else:
            sys.exit("quantize.py: static quantisation needs --calib-npy or --calib-random")
        method = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
                  "percentile": CalibrationMethod.Percentile}[a.method]
        fmt = QuantFormat.QDQ if a.mode == "static-qdq" else QuantFormat.QOperator
        quantize_static(a.fp32, a.int8, ArrayReader(name, batches), quant_format=fmt,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        per_channel=a.per_channel, calibrate_method=method)

    if a.run_input:
        with open(a.run_input) as f:
            spec = json.load(f)
        x = np.asarray(spec["values"], dtype=np.float32).reshape(spec["shape"])
        sess = ort.InferenceSession(a.int8, providers=["CPUExecutionProvider"])
        out = sess.run(None, {sess.get_inputs()[0].name: x})[0]
        print(json.dumps({"shape": list(out.shape), "values": [float(v) for v in out.ravel()]}))


if __name__ == "__main__":
    main()

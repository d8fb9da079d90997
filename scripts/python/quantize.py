#!/usr/bin/env python3
"""Quantise an fp32 ONNX model to int8 with ONNX Runtime's tools (run with .deps/venv/bin/python).

Calibration data: `--calib-npy FILE` (an array of inputs stacked on axis 0, for the model's first
input; `vibe-edge quantize` writes it from the user's video with the detector's own
preprocessing) or `--calib-random N --seed S` (uniform inputs in [lo, hi], for tests).

What to quantise: either a named `--recipe` (`--list-recipes` prints them) or the single options
(`--mode`, `--per-channel`, `--method`, ...). Recipes can leave parts of a YOLOX graph in fp32:
`stem` (the Focus slices and the first conv), `head` (the prediction convs, their sigmoids and
the concats/reshapes/transpose after them: the output tensor mixes box offsets and
probabilities, which one int8 scale cannot hold), `headfull` (the whole head: also the cls/reg branches and the head stems), `dw` (depthwise
convs), `dwact` (depthwise convs with their SiLU), `spp` (the SPP block).

The CPU decides the weights' type (`--weights auto`, the default): ONNX Runtime's x86 int8 kernels
multiply u8 activations by s8 weights with `vpmaddubsw`, which sums pairs of products into int16
and saturates, unless the CPU has VNNI (AVX512-VNNI, AVX-VNNI or AMX), whose instructions
accumulate in int32. With VNNI the weights are s8; without it they are u8 (asymmetric), which
ONNX Runtime runs with its U8U8 kernels (16-bit products, no saturation, all 8 bits kept).
`--weights s8-7bit` is the other documented remedy (`reduce_range`: s8 weights cut to 7 bits);
it was measured less faithful on YOLOX-nano (BENCHMARKS.md). What was chosen and on which CPU is
written into the int8 model's metadata (`vibe.quant.*`), so that the runtime can warn when a
model with s8 weights is run on a CPU without VNNI.

Optionally runs the int8 model on one input (`--run-input FILE.json` with {"shape": [...],
"values": [...]}) and prints its first output as JSON, so a caller can compare ONNX Runtime in
Python with ONNX Runtime from Rust.
"""
import argparse
import json
import os
import sys
import tempfile

import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                      QuantType, quantize_dynamic, quantize_static)

# name -> settings. fmt: qdq | qoperator | dynamic; act: u8 | s8; exclude: parts left in fp32.
# weights None = decided by the CPU (see decide_weights): "s8", "s8-7bit" (reduce_range) or "u8".
BASE = dict(fmt="qdq", act="u8", act_sym=False, per_channel=True, weights=None,
            method="minmax", exclude=(), op_types=None, percentile=99.999)
RECIPES = {
    # Everything int8 (the "fast" end of the frontier).
    "qdq-all": dict(),
    "qoperator-all": dict(fmt="qoperator"),
    # The output head (and optionally the stem) kept in fp32.
    "qdq-head-fp32": dict(exclude=("head",)),
    "qoperator-head-fp32": dict(fmt="qoperator", exclude=("head",)),
    "qdq-stem-head-fp32": dict(exclude=("stem", "head")),
    "qoperator-stem-head-fp32": dict(fmt="qoperator", exclude=("stem", "head")),
    # Calibration method / symmetry / range variations of the head-fp32 recipe.
    "qdq-head-fp32-percentile": dict(exclude=("head",), method="percentile"),
    "qdq-head-fp32-entropy": dict(exclude=("head",), method="entropy"),
    "qdq-head-fp32-s8sym": dict(exclude=("head",), act="s8", act_sym=True),
    "qdq-head-fp32-reduce": dict(exclude=("head",), weights="s8-7bit"),
    "qdq-head-fp32-pertensor": dict(exclude=("head",), per_channel=False),
    "qoperator-head-fp32-percentile": dict(fmt="qoperator", exclude=("head",), method="percentile"),
    # Only the convolutions int8 (SiLU's Sigmoid/Mul in fp32).
    "qdq-conv-only-head-fp32": dict(exclude=("head",), op_types=["Conv"]),
    # The README's faithful recipe: stem, depthwise convs and head in fp32, percentile.
    "qdq-faithful": dict(exclude=("stem", "dw", "head"), method="percentile"),
    "qdq-all-percentile": dict(method="percentile"),
    "qdq-all-p9999": dict(method="percentile", percentile=99.99),
    "qdq-all-entropy": dict(method="entropy"),
    "qoperator-all-percentile": dict(fmt="qoperator", method="percentile"),
    "qdq-stem-fp32-percentile": dict(exclude=("stem",), method="percentile"),
    "qdq-dw-fp32-percentile": dict(exclude=("dw",), method="percentile"),
    "qdq-faithful-entropy": dict(exclude=("stem", "dw", "head"), method="entropy"),
    "qdq-headfull-fp32": dict(exclude=("head", "headfull")),
    "qdq-headfull-fp32-percentile": dict(exclude=("head", "headfull"), method="percentile"),
    "qdq-stem-headfull-fp32-percentile": dict(exclude=("stem", "head", "headfull"), method="percentile"),
    "qdq-stem-head-fp32-percentile": dict(exclude=("stem", "head"), method="percentile"),
    "qdq-stem-dw-head-fp32": dict(exclude=("stem", "dw", "head")),
    "qdq-stem-dwact-head-fp32": dict(exclude=("stem", "dwact", "head")),
    "qdq-stem-dwact-head-fp32-entropy": dict(exclude=("stem", "dwact", "head"), method="entropy"),
    "qdq-stem-dwact-spp-head-fp32": dict(exclude=("stem", "dwact", "spp", "head")),
    "qdq-spp-head-fp32": dict(exclude=("spp", "head")),
    "qdq-stem-spp-head-fp32": dict(exclude=("stem", "spp", "head")),
    "qdq-first60": dict(exclude=("stem", "from:60")),
    "qdq-first100": dict(exclude=("stem", "from:100")),
    "qdq-first160": dict(exclude=("stem", "dwact", "from:160")),
    # 16-bit activations, int8 weights (A16W8): for accelerators that run it; on a CPU the
    # 16-bit QDQ pairs run as fp32 operators between (de)quantisations.
    "qdq-a16w8": dict(act="u16", exclude=("head",)),
    "qdq-sensitive-fp32": dict(exclude=("stem", "dwact", "spp", "head",
                                        "convs:Conv_47+Conv_119+Conv_165+Conv_73+Conv_113+Conv_67+Conv_159")),
    "qdq-dark2-sensitive-fp32": dict(exclude=("to:70", "dwact", "spp", "head",
                                              "convs:Conv_119+Conv_165+Conv_73+Conv_113+Conv_159")),
    "qdq-dark3-sensitive-fp32": dict(exclude=("to:110", "dwact", "spp", "head",
                                              "convs:Conv_119+Conv_165+Conv_113+Conv_159")),
    "qdq-dark2-sensitive-headfull-fp32": dict(exclude=("to:70", "dwact", "spp", "head", "headfull",
                                                       "convs:Conv_119+Conv_165+Conv_73+Conv_113+Conv_159")),
    "dynamic": dict(fmt="dynamic"),
}


# CPU flags (as /proc/cpuinfo spells them) that give ONNX Runtime's int8 kernels int32
# accumulation, so u8 x s8 products cannot saturate.
VNNI_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")
# Flags recorded in the model's metadata: the x86 vector extensions that choose the int8 kernel.
RECORDED_FLAGS = ("avx2", "avx512f", "avx512bw") + VNNI_FLAGS


def cpu_int8_features(cpuinfo="/proc/cpuinfo"):
    """The recorded CPU flags of this machine (a sorted list; empty when unknown)."""
    try:
        with open(cpuinfo) as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return sorted(flag for flag in RECORDED_FLAGS if flag in flags)
    except OSError:
        pass
    return []


def decide_weights(choice, features):
    """The weights' type and why: as asked, or for `auto` s8 where the CPU has VNNI, else u8."""
    if choice != "auto":
        return choice, f"asked (--weights {choice})"
    vnni = [flag for flag in features if flag in VNNI_FLAGS]
    if vnni:
        return "s8", f"this CPU has {'+'.join(vnni)}: u8 x s8 kernels accumulate in int32"
    return "u8", "this CPU has no VNNI: u8 x s8 pairs could saturate int16, so u8 weights (U8U8 kernels)"


def record_metadata(path, props):
    """Adds `props` (str -> str) to the model's metadata_props, replacing same-named entries."""
    model = onnx.load(path)
    keep = [p for p in model.metadata_props if p.key not in props]
    del model.metadata_props[:]
    model.metadata_props.extend(keep)
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, path)


class ArrayReader(CalibrationDataReader):
    """Feeds calibration inputs one at a time."""

    def __init__(self, name, batches):
        self.name = name
        self.batches = batches
        self.it = iter(batches)

    def get_next(self):
        batch = next(self.it, None)
        return None if batch is None else {self.name: batch}

    def rewind(self):
        self.it = iter(self.batches)


def input_shape(model, index=0):
    inp = model.graph.input[index]
    dims = [d.dim_value if d.dim_value > 0 else 1 for d in inp.type.tensor_type.shape.dim]
    return inp.name, dims


def excluded_nodes(model, parts):
    """Names of the nodes of `parts` (stem, head, dw) in a YOLOX-style graph."""
    g = model.graph
    inits = {i.name: i for i in g.initializer}
    consumers = {}
    for n in g.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    names = set()
    if "head" in parts:
        # The prediction convs (head.*_preds.*) and everything downstream of them.
        frontier = [n for n in g.node if n.op_type == "Conv" and any("_preds" in i for i in n.input)]
        if not frontier:
            # Without names: the convs whose output reaches the graph output only through
            # non-conv ops.
            sys.stderr.write("quantize.py: no head.*_preds conv found; 'head' excludes nothing\n")
        while frontier:
            n = frontier.pop()
            if n.name in names:
                continue
            names.add(n.name)
            for o in n.output:
                frontier.extend(consumers.get(o, []))
    if "headfull" in parts:
        # The whole detection head: the prediction convs and, going back from them, every node
        # whose outputs feed only nodes already taken (the cls/reg branches and the head stems),
        # stopping at a Concat (the end of the neck's CSP blocks).
        producer = {o: n for n in g.node for o in n.output}
        taken = {n.name for n in g.node if n.op_type == "Conv" and any("_preds" in i for i in n.input)}
        frontier = [n for n in g.node if n.name in taken]
        while frontier:
            n = frontier.pop()
            for i in n.input:
                p = producer.get(i)
                if p is None or p.name in taken or p.op_type == "Concat":
                    continue
                if all(c.name in taken for o in p.output for c in consumers.get(o, [])):
                    taken.add(p.name)
                    frontier.append(p)
            # a node may become takeable after a sibling is taken: retry the whole set once more
            if not frontier:
                grown = [p for p in g.node if p.name not in taken and p.op_type != "Concat"
                         and any(c for o in p.output for c in consumers.get(o, []))
                         and all(c.name in taken for o in p.output for c in consumers.get(o, []))]
                for p in grown:
                    taken.add(p.name)
                frontier.extend(grown)
        names |= taken
    if "stem" in parts:
        # Nodes fed by the graph input, up to and including the first conv and its SiLU.
        inp = g.input[0].name
        frontier = list(consumers.get(inp, []))
        while frontier:
            n = frontier.pop()
            if n.name in names:
                continue
            names.add(n.name)
            if n.op_type == "Conv":
                for o in n.output:
                    names.update(c.name for c in consumers.get(o, []) if c.op_type in ("Sigmoid", "Mul"))
                continue
            for o in n.output:
                frontier.extend(consumers.get(o, []))
    for part in parts:
        if part.startswith("convs:"):
            # Named convs with their SiLU (found most sensitive to int8 weights by fake-quantising
            # one conv at a time).
            wanted = set(part[6:].split("+"))
            missing = wanted - {n.name for n in g.node}
            if missing:
                sys.stderr.write(f"quantize.py: warning: no node {', '.join(sorted(missing))} in this graph "
                                 "(these recipes were tuned on yolox_nano.onnx); they stay int8\n")
            for n in g.node:
                if n.name in wanted:
                    names.add(n.name)
                    for o in n.output:
                        names.update(c.name for c in consumers.get(o, []) if c.op_type in ("Sigmoid", "Mul"))
        if part.startswith("to:"):
            # Every node before this position (the first, highest-resolution layers).
            names.update(n.name for n in g.node[:int(part[3:])])
        if part.startswith("from:"):
            # Every node from this position of the topological order on (the deep layers, neck and
            # head); the first ones, at the highest resolutions, stay int8.
            names.update(n.name for n in g.node[int(part[5:]):])
    if "spp" in parts:
        # The SPP block: the conv (and SiLU) feeding the MaxPools, the MaxPools, their Concat and
        # the conv (and SiLU) after it. Its 1x1 convs sum many channels of wide-range inputs.
        producer = {o: n for n in g.node for o in n.output}

        def with_silu(conv):
            out = {conv.name}
            for o in conv.output:
                out.update(c.name for c in consumers.get(o, []) if c.op_type in ("Sigmoid", "Mul"))
            return out

        for mp in [n for n in g.node if n.op_type == "MaxPool"]:
            names.add(mp.name)
            mul = producer.get(mp.input[0])
            if mul is not None and mul.op_type == "Mul":
                conv = producer.get(mul.input[0])
                if conv is not None and conv.op_type == "Conv":
                    names.update(with_silu(conv))
            for c in consumers.get(mp.output[0], []):
                if c.op_type == "Concat":
                    names.add(c.name)
                    names.update(n for cc in consumers.get(c.output[0], []) if cc.op_type == "Conv"
                                 for n in with_silu(cc))
    if "dwact" in parts:
        # Depthwise convs together with their SiLU (Sigmoid, Mul): their outputs stay fp32.
        for n in g.node:
            if n.op_type == "Conv" and next((a.i for a in n.attribute if a.name == "group"), 1) > 1:
                names.add(n.name)
                for o in n.output:
                    names.update(c.name for c in consumers.get(o, []) if c.op_type in ("Sigmoid", "Mul"))
    if "dw" in parts:
        for n in g.node:
            if n.op_type != "Conv":
                continue
            group = next((a.i for a in n.attribute if a.name == "group"), 1)
            if group > 1:
                names.add(n.name)
    return sorted(names)


def prepare(fp32_path, workdir):
    """opset ≥ 13 (per-channel QDQ needs it) and ORT's quantisation pre-processing."""
    model = onnx.load(fp32_path)
    opset = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), 13)
    path = fp32_path
    if opset < 13:
        model = onnx.version_converter.convert_version(model, 13)
        path = os.path.join(workdir, "opset13.onnx")
        onnx.save(model, path)
    try:
        from onnxruntime.quantization.shape_inference import quant_pre_process
        pre = os.path.join(workdir, "pre.onnx")
        quant_pre_process(path, pre, skip_symbolic_shape=True)
        path = pre
    except Exception as e:  # pre-processing is an optimisation; quantise without it
        sys.stderr.write(f"quantize.py: pre-processing skipped ({e})\n")
    return path


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("fp32", nargs="?")
    p.add_argument("int8", nargs="?")
    p.add_argument("--recipe", help="a named recipe (see --list-recipes); overrides the options below")
    p.add_argument("--list-recipes", action="store_true")
    p.add_argument("--mode", choices=["static-qdq", "static-qoperator", "dynamic"], default="static-qdq")
    p.add_argument("--calib-npy")
    p.add_argument("--calib-random", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lo", type=float, default=-1.0)
    p.add_argument("--hi", type=float, default=1.0)
    p.add_argument("--per-channel", action="store_true")
    p.add_argument("--method", choices=["minmax", "entropy", "percentile"], default="minmax")
    p.add_argument("--weights", choices=["auto", "s8", "s8-7bit", "u8"], default="auto",
                   help="weights' type: auto = s8 with VNNI, u8 without (a recipe that names it wins)")
    p.add_argument("--cpuinfo", default="/proc/cpuinfo", help=argparse.SUPPRESS)  # tests
    p.add_argument("--run-input", help="JSON file {shape, values}: run the int8 model on it")
    a = p.parse_args()

    if a.list_recipes:
        for name, r in RECIPES.items():
            s = {**BASE, **r}
            print(f"{name}: {s['fmt']}, activations {s['act']}{' symmetric' if s['act_sym'] else ''}, "
                  f"{'per-channel' if s['per_channel'] else 'per-tensor'} weights, {s['method']}"
                  f", weights {s['weights'] or 'by CPU'}"
                  f"{', fp32: ' + '+'.join(s['exclude']) if s['exclude'] else ''}"
                  f"{', ops: ' + '+'.join(s['op_types']) if s['op_types'] else ''}")
        return
    if not a.fp32 or not a.int8:
        p.error("the fp32 and int8 model paths are required")
    if not os.path.isfile(a.fp32):
        sys.exit(f"quantize.py: model file {a.fp32} not found")
    if a.recipe:
        if a.recipe not in RECIPES:
            sys.exit(f"quantize.py: unknown recipe {a.recipe!r}; known: {', '.join(RECIPES)}")
        s = {**BASE, **RECIPES[a.recipe]}
    else:
        s = {**BASE, "fmt": {"static-qdq": "qdq", "static-qoperator": "qoperator", "dynamic": "dynamic"}[a.mode],
             "per_channel": a.per_channel, "method": a.method}

    features = cpu_int8_features(a.cpuinfo)
    if s["weights"] is None:
        s["weights"], why = decide_weights(a.weights, features)
    else:
        why = f"recipe {a.recipe} sets it"
    print(f"weights {s['weights']}: {why}")
    weight_type = QuantType.QUInt8 if s["weights"] == "u8" else QuantType.QInt8
    reduce_range = s["weights"] == "s8-7bit"

    model = onnx.load(a.fp32)
    name, shape = input_shape(model)
    if s["fmt"] == "dynamic":
        quantize_dynamic(a.fp32, a.int8, weight_type=weight_type, per_channel=s["per_channel"],
                         reduce_range=reduce_range)
    else:
        if a.calib_npy:
            data = np.load(a.calib_npy).astype(np.float32)
            if data.ndim != len(shape) or list(data.shape[1:]) != shape[1:]:
                sys.exit(f"quantize.py: calibration array {a.calib_npy} has shape {list(data.shape)}, "
                         f"the model input {name} takes {shape}")
            batches = [data[i:i + 1] for i in range(data.shape[0])]
        elif a.calib_random > 0:
            rng = np.random.default_rng(a.seed)
            batches = [rng.uniform(a.lo, a.hi, size=shape).astype(np.float32) for _ in range(a.calib_random)]
        else:
            sys.exit("quantize.py: static quantisation needs --calib-npy or --calib-random")
        method = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
                  "percentile": CalibrationMethod.Percentile}[s["method"]]
        fmt = QuantFormat.QDQ if s["fmt"] == "qdq" else QuantFormat.QOperator
        with tempfile.TemporaryDirectory() as work:
            src = prepare(a.fp32, work) if a.recipe else a.fp32
            exclude = excluded_nodes(onnx.load(src), s["exclude"]) if s["exclude"] else []
            # u8 weights are asymmetric (a zero point), s8 weights symmetric
            extra = {"ActivationSymmetric": s["act_sym"], "WeightSymmetric": s["weights"] != "u8"}
            if s["method"] == "percentile":
                extra["CalibPercentile"] = s["percentile"]
            kwargs = dict(quant_format=fmt,
                          activation_type={"s8": QuantType.QInt8, "u8": QuantType.QUInt8, "u16": QuantType.QUInt16}[s["act"]],
                          weight_type=weight_type, per_channel=s["per_channel"],
                          reduce_range=reduce_range, calibrate_method=method,
                          nodes_to_exclude=exclude, extra_options=extra)
            if s["op_types"]:
                kwargs["op_types_to_quantize"] = s["op_types"]
            quantize_static(src, a.int8, ArrayReader(name, batches), **kwargs)
        if a.recipe:
            print(f"recipe {a.recipe}: {len(batches)} calibration inputs, {len(exclude)} nodes left in fp32")
    record_metadata(a.int8, {
        "vibe.quant.weights": s["weights"],
        "vibe.quant.activations": "dynamic" if s["fmt"] == "dynamic" else s["act"],
        "vibe.quant.cpu_flags": ",".join(features) or "unknown",
        "vibe.quant.recipe": a.recipe or a.mode,
    })

    if a.run_input:
        with open(a.run_input) as f:
            spec = json.load(f)
        x = np.asarray(spec["values"], dtype=np.float32).reshape(spec["shape"])
        sess = ort.InferenceSession(a.int8, providers=["CPUExecutionProvider"])
        out = sess.run(None, {sess.get_inputs()[0].name: x})[0]
        print(json.dumps({"shape": list(out.shape), "values": [float(v) for v in out.ravel()]}))


if __name__ == "__main__":
    main()

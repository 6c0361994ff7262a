"""ONNX stand-ins for GEAR-SONIC's encoder and decoder, with the real I/O names and shapes.

The real weights (HuggingFace nvidia/GEAR-SONIC) cannot be fetched here, so tests and the
benchmark build their own models:

- :func:`random_encoder` / :func:`random_decoder`: random weights, the real layer widths
  (encoders MLP [2048, 1024, 512, 512] SiLU x 3 with one-hot mode weighting; decoder MLP
  [2048, 2048, 1024, 1024, 512, 512] SiLU), or small widths for fast tests;
- :func:`slice_model`: a "probe" whose output copies ``obs[:, start:start + width]``, so a test
  can read any observation slot back through the real onnxruntime path; with other names or
  widths it is also the malformed model of the refusal tests.

Assumed encoder graph (what ``SonicPolicy``'s pruning expects; the real export could not be
inspected): mode = obs[:, 0] -> Cast int64 -> OneHot(3); branch k: its own input slots ->
MLP -> FSQ-like quantiser (round(tanh(z) * L) / L); tokens = ReduceSum(Concat(Unsqueeze(t_k),
axis 1) * Unsqueeze(onehot, 2), axis 1). Opset 13, as SONIC's exporter uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 13
IR_VERSION = 8  # onnxruntime 1.23 reads it; newer onnx writes newer IR by default

ENCODER_HIDDEN = (2048, 1024, 512, 512)
DECODER_HIDDEN = (2048, 2048, 1024, 1024, 512, 512)
SMALL_ENCODER_HIDDEN = (48, 32, 16, 16)
SMALL_DECODER_HIDDEN = (64, 48, 32, 32, 16, 16)

ENCODER_DIM, TOKEN_DIM, DECODER_DIM, ACTION_DIM = 1762, 64, 994, 29

# Input slots of each encoder branch (our choice, following the observation table of
# research/sonic.md 3.1): g1 = joint pos/vel + 10-frame anchor; teleop = root z, single anchor,
# lower body, VR; smpl = SMPL joints, SMPL anchor, wrists.
BRANCH_SLOTS: tuple[tuple[tuple[int, int], ...], ...] = (
    ((4, 584), (601, 661)),
    ((584, 601), (661, 922)),
    ((922, 1762),),
)


class _Graph:
    """Accumulates nodes and initializers with unique names."""

    def __init__(self, rng: np.random.Generator | None = None):
        self.nodes: list[onnx.NodeProto] = []
        self.inits: list[onnx.TensorProto] = []
        self.rng = rng
        self.count = 0

    def name(self, base: str) -> str:
        self.count += 1
        return f"{base}_{self.count}"

    def const(self, value: np.ndarray, base: str = "c") -> str:
        n = self.name(base)
        self.inits.append(numpy_helper.from_array(np.asarray(value), n))
        return n

    def op(self, op_type: str, inputs: list[str], base: str | None = None, **attrs) -> str:
        out = self.name(base or op_type.lower())
        self.nodes.append(helper.make_node(op_type, inputs, [out], name=out + "_node", **attrs))
        return out

    def slice_cols(self, x: str, start: int, stop: int) -> str:
        return self.op("Slice", [x, self.const(np.array([start], np.int64)),
                                 self.const(np.array([stop], np.int64)),
                                 self.const(np.array([1], np.int64))], "slice")

    def linear(self, x: str, fan_in: int, fan_out: int, base: str) -> str:
        # 1 / sqrt(fan_in) keeps activations O(1) through deep layers (no inf in the test nets).
        w = (self.rng.standard_normal((fan_in, fan_out)) / np.sqrt(fan_in)).astype(np.float32)
        b = (0.1 * self.rng.standard_normal(fan_out)).astype(np.float32)
        return self.op("Add", [self.op("MatMul", [x, self.const(w, base + "_w")]),
                               self.const(b, base + "_b")])

    def mlp(self, x: str, fan_in: int, hidden: tuple[int, ...], fan_out: int, base: str) -> str:
        for i, width in enumerate(hidden):
            z = self.linear(x, fan_in, width, f"{base}_l{i}")
            x = self.op("Mul", [z, self.op("Sigmoid", [z])], f"{base}_silu")  # SiLU as exported
            fan_in = width
        return self.linear(x, fan_in, fan_out, f"{base}_out")


def _model(g: _Graph, in_dim: int, in_name: str, out: str, out_name: str, out_dim: int,
           dynamic_batch: bool) -> onnx.ModelProto:
    batch = "batch" if dynamic_batch else 1
    g.nodes.append(helper.make_node("Identity", [out], [out_name], name="output_identity"))
    graph = helper.make_graph(
        g.nodes, "sonic_stand_in",
        [helper.make_tensor_value_info(in_name, TensorProto.FLOAT, [batch, in_dim])],
        [helper.make_tensor_value_info(out_name, TensorProto.FLOAT, [batch, out_dim])],
        initializer=g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="s3 sonic_models")
    model.ir_version = IR_VERSION
    onnx.checker.check_model(model)
    return model


def random_encoder(hidden: tuple[int, ...] = ENCODER_HIDDEN, dynamic_batch: bool = False,
                   seed: int = 0, fsq_levels: int = 8, in_dim: int = ENCODER_DIM,
                   token_dim: int = TOKEN_DIM, in_name: str = "obs_dict",
                   out_name: str = "encoded_tokens") -> onnx.ModelProto:
    """Three random MLP encoders weighted by one-hot(obs[:, 0]): obs (N, 1762) -> tokens (N, 64).

    The structure is the one described in the module docstring; FSQ-like output quantised to
    steps of 1 / ``fsq_levels`` in [-1, 1].
    """
    g = _Graph(np.random.default_rng(seed))
    x = in_name
    mode = g.op("Cast", [g.slice_cols(x, 0, 1)], "mode", to=TensorProto.INT64)
    mode = g.op("Squeeze", [mode, g.const(np.array([1], np.int64))], "mode")
    onehot = g.op("OneHot", [mode, g.const(np.array(3, np.int64)),
                             g.const(np.array([0.0, 1.0], np.float32))], "onehot", axis=-1)
    tokens = []
    for k, slots in enumerate(BRANCH_SLOTS):
        slots = tuple((a, min(b, in_dim)) for a, b in slots if a < in_dim)
        parts = [g.slice_cols(x, a, b) for a, b in slots]
        feats = parts[0] if len(parts) == 1 else g.op("Concat", parts, "feats", axis=1)
        width = sum(b - a for a, b in slots)
        z = g.mlp(feats, width, hidden, token_dim, f"enc{k}")
        lv = g.const(np.array(fsq_levels, np.float32), "levels")
        q = g.op("Div", [g.op("Round", [g.op("Mul", [g.op("Tanh", [z]), lv])]), lv], "fsq")
        tokens.append(g.op("Unsqueeze", [q, g.const(np.array([1], np.int64))], "token"))
    stacked = g.op("Concat", tokens, "stacked", axis=1)
    weights = g.op("Unsqueeze", [onehot, g.const(np.array([2], np.int64))], "weights")
    mixed = g.op("Mul", [stacked, weights], "mixed")
    out = g.op("ReduceSum", [mixed, g.const(np.array([1], np.int64))], "tokens", keepdims=0)
    return _model(g, in_dim, in_name, out, out_name, token_dim, dynamic_batch)


def random_decoder(hidden: tuple[int, ...] = DECODER_HIDDEN, dynamic_batch: bool = False,
                   seed: int = 1, in_dim: int = DECODER_DIM, out_dim: int = ACTION_DIM,
                   in_name: str = "obs_dict", out_name: str = "action") -> onnx.ModelProto:
    """Random MLP decoder: obs (N, 994) -> action (N, 29), SiLU hidden layers, linear output."""
    g = _Graph(np.random.default_rng(seed))
    out = g.mlp(in_name, in_dim, hidden, out_dim, "dec")
    return _model(g, in_dim, in_name, out, out_name, out_dim, dynamic_batch)


def slice_model(in_dim: int, start: int, out_dim: int, in_name: str = "obs_dict",
                out_name: str = "action", dynamic_batch: bool = False) -> onnx.ModelProto:
    """Probe: output (N, out_dim) = input[:, start:start + out_dim] (must fit in in_dim)."""
    if start + out_dim > in_dim:
        raise ValueError(f"slots {start}..{start + out_dim} do not fit in width {in_dim}")
    g = _Graph()
    return _model(g, in_dim, in_name, g.slice_cols(in_name, start, start + out_dim), out_name,
                  out_dim, dynamic_batch)


def probe_encoder(start: int, dynamic_batch: bool = False) -> onnx.ModelProto:
    """encoded_tokens = obs_dict[:, start:start + 64] of the 1762-wide encoder input."""
    return slice_model(ENCODER_DIM, start, TOKEN_DIM, out_name="encoded_tokens",
                       dynamic_batch=dynamic_batch)


def probe_decoder(start: int, dynamic_batch: bool = False) -> onnx.ModelProto:
    """action = obs_dict[:, start:start + 29] of the 994-wide decoder input."""
    return slice_model(DECODER_DIM, start, ACTION_DIM, out_name="action",
                       dynamic_batch=dynamic_batch)


def write_models(folder: str | Path, encoder: onnx.ModelProto | None,
                 decoder: onnx.ModelProto | None) -> Path:
    """Write model_encoder.onnx / model_decoder.onnx (None: leave that file out) into folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for model, name in ((encoder, "model_encoder.onnx"), (decoder, "model_decoder.onnx")):
        if model is not None:
            onnx.save(model, str(folder / name))
    return folder


def write_random(folder: str | Path, small: bool = True, dynamic_batch: bool = False,
                 seed: int = 0) -> Path:
    """Random encoder + decoder, small widths (fast tests) or the real ones (benchmark)."""
    enc_h, dec_h = (SMALL_ENCODER_HIDDEN, SMALL_DECODER_HIDDEN) if small else (
        ENCODER_HIDDEN, DECODER_HIDDEN)
    return write_models(folder, random_encoder(enc_h, dynamic_batch, seed),
                        random_decoder(dec_h, dynamic_batch, seed + 1))

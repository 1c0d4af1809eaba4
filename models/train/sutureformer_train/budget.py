"""Deployment figures of one family member: compute per frame, weight bytes, streaming memory.

Issue 10's student budgets (a microcontroller must hold the student):

- per-frame multiply-adds at most 1/8 of the reference teacher's;
- weights (the bundle's runtime tensors, f32) at most 1 MB;
- native streaming memory at T = 256 frames, core's ``Model::stream_len(256)`` f32 values,
  at most 512 KB.

``stream_values`` re-implements core's ``Model::stream_regions`` (core/src/model/mod.rs:
key/value cache, features, outputs, repacked convolution weights, per-frame work) so the
figures can be checked before a model exists; the tests compare it with the native
runtime's own value (``sutureformer stream-check``).
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import CROP_SIZE, N_ACTIONS, TEACHER, Architecture

#: Budgets of issue 10, bytes and a ratio (1 MB and 512 KB read as decimal, the stricter).
MAX_WEIGHT_BYTES = 1_000_000
MAX_STREAM_BYTES = 512_000
MAX_FRAME_MACS_RATIO = 1.0 / 8.0
#: The clip length at which the streaming memory and the attention cost are counted.
BUDGET_FRAMES = 256
#: core's nn constants behind a convolution's work buffer: CONV_CHANNELS (output channels
#: of a position tile), MAX_CONV_TILE (positions of one tile) and STAGE_POSITIONS (grid
#: positions staged at once).
CONV_CHANNELS = 4
MAX_CONV_TILE = 64
STAGE_POSITIONS = 1024


def conv_work_values(c_in: int, stride: int, h: int, w: int) -> int:
    """core's ``Conv3x3::packed_work_len_for`` on x86-64 and wasm32 (the Cortex-M build
    sizes only the register kernel's part, so its figure is smaller): the larger of the
    position tiles' buffer (``ConvGrid``'s phase planes, a tile's slack and the stage of
    one chunk of rows) and the register kernel's zero-padded planes."""
    s = max(stride, 1)
    rows, cols = -(-(h + 2) // s), -(-(w + 2) // s)
    out_rows = (h - 1) // s + 1 if h else 0
    chunk = max(1, STAGE_POSITIONS // max(cols, 1))
    stage = min(chunk, out_rows) * cols + MAX_CONV_TILE
    tiles = c_in * s * s * rows * cols + MAX_CONV_TILE + CONV_CHANNELS * stage
    padded = c_in * (h + 2) * (w + 2)
    return max(tiles, padded)


def conv_sizes(arch: Architecture, crop: int = CROP_SIZE) -> list[tuple[int, int, int, int]]:
    """(c_in, c_out, stride, input edge) of every convolution."""
    out, h = [], crop
    ch, st = arch.cnn_channels, arch.cnn_strides
    for i, s in enumerate(st):
        out.append((ch[i], ch[i + 1], s, h))
        h = (h - 1) // s + 1
    return out


def conv_macs(arch: Architecture, crop: int = CROP_SIZE) -> int:
    """Multiply-adds of one frame's convolutions (core's ``Model::conv_macs``)."""
    total = 0
    for c_in, c_out, s, h in conv_sizes(arch, crop):
        ho = (h - 1) // s + 1
        total += ho * ho * c_in * c_out * 9
    return total


def frame_macs(arch: Architecture, context: int = BUDGET_FRAMES, crop: int = CROP_SIZE) -> int:
    """Multiply-adds of encoding one new frame with `context` frames visible to it: the
    convolutions, the CNN projection, the coordinate encoder, the frame embedding and one
    row of every Transformer layer (q/k/v, scores and weighted values over `context`
    keys, output projection, feed-forward). Pooling, norms and activations are not counted."""
    a = arch
    coord = a.coord_in * a.coord_hidden + a.coord_hidden * a.coord_out
    layer = (3 * a.d_model * a.d_model + 2 * context * a.d_model + a.d_model * a.d_model
             + 2 * a.d_model * a.d_ff)
    return (conv_macs(a, crop) + a.cnn_channels[-1] * a.cnn_feat + coord
            + (a.cnn_feat + a.coord_out) * a.d_model + a.n_layers * layer)


def step_macs(arch: Architecture) -> int:
    """Multiply-adds of one policy step (three coordinate encoders, step feature, heads)."""
    a = arch
    coord = a.coord_in * a.coord_hidden + a.coord_hidden * a.coord_out

    def mlp(dims):
        return sum(x * y for x, y in zip(dims, dims[1:]))

    return (3 * coord + a.step_inputs * a.step_dim + mlp([a.d_state, *a.dir_hidden, N_ACTIONS])
            + mlp([a.d_state, *a.mag_hidden, 1]))


def weight_values(arch: Architecture) -> int:
    """f32 values of the runtime tensors (WEIGHTS.md: encoder and policy, BatchNorm folded
    into convolution biases; no critics)."""
    a = arch

    def lin(i, o):
        return i * o + o

    def mlp(dims):
        return sum(lin(x, y) for x, y in zip(dims, dims[1:]))

    convs = sum(c_in * c_out * 9 + c_out for c_in, c_out, _, _ in conv_sizes(a))
    coord = mlp([a.coord_in, a.coord_hidden, a.coord_out])
    layer = lin(a.d_model, 3 * a.d_model) + lin(a.d_model, a.d_model) + lin(a.d_model, a.d_ff) \
        + lin(a.d_ff, a.d_model) + 4 * a.d_model
    encoder = (convs + lin(a.cnn_channels[-1], a.cnn_feat) + coord
               + lin(a.cnn_feat + a.coord_out, a.d_model) + a.max_len * a.d_model
               + a.n_layers * layer + 2 * a.d_model)
    policy = (3 * coord + lin(a.step_inputs, a.step_dim) + mlp([a.d_state, *a.dir_hidden, N_ACTIONS])
              + mlp([a.d_state, *a.mag_hidden, 1]))
    return encoder + policy


def stream_slots(capacity: int, stride: int) -> int:
    """Cache slots of a stream (core's ``stream::slots``): on-stride frames + one newest."""
    if capacity == 0:
        return 0
    if stride <= 1:
        return capacity
    return (capacity - 1) // stride + 2


def stream_values(arch: Architecture, capacity: int = BUDGET_FRAMES, stride: int = 1,
                  crop: int = CROP_SIZE) -> int:
    """core's ``Model::stream_len(capacity)``: f32 values of a stream's memory."""
    a = arch
    n = stream_slots(capacity, stride)
    act = work = 0
    for c_in, c_out, s, h in conv_sizes(a, crop):
        ho = (h - 1) // s + 1
        act = max(act, c_out * ho * ho)
        work = max(work, conv_work_values(c_in, s, h, h))
    cnn = 2 * act + work + a.cnn_channels[-1]
    coord = a.coord_in + a.coord_hidden
    embed = a.cnn_feat + a.coord_out + coord
    attn = 3 * a.d_model + a.d_model + a.d_model + a.d_ff + n
    frame = a.d_model + max(embed, attn)
    packed = sum(c_in * 9 * c_out for c_in, c_out, _, _ in conv_sizes(a, crop))
    return (a.n_layers * n * 2 * a.d_model + n * a.cnn_feat + n * a.d_model + packed
            + max(cnn, frame))


@dataclass(frozen=True)
class Budget:
    """The figures of one architecture against the reference teacher."""

    conv_macs: int
    frame_macs: int
    teacher_conv_macs: int
    teacher_frame_macs: int
    weight_bytes: int
    stream_bytes: int
    frames: int
    obs_stride: int

    @property
    def frame_macs_ratio(self) -> float:
        return self.frame_macs / self.teacher_frame_macs

    @property
    def conv_macs_ratio(self) -> float:
        return self.conv_macs / self.teacher_conv_macs

    def violations(self) -> list[str]:
        """Each budget this architecture exceeds, as a sentence; empty when all hold."""
        out = []
        if self.frame_macs_ratio > MAX_FRAME_MACS_RATIO:
            out.append(f"per-frame multiply-adds {self.frame_macs} are {self.frame_macs_ratio:.3f} "
                       f"of the teacher's {self.teacher_frame_macs} (at most 1/8)")
        if self.weight_bytes > MAX_WEIGHT_BYTES:
            out.append(f"weights {self.weight_bytes} B exceed {MAX_WEIGHT_BYTES} B")
        if self.stream_bytes > MAX_STREAM_BYTES:
            out.append(f"stream memory at T={self.frames} {self.stream_bytes} B exceeds "
                       f"{MAX_STREAM_BYTES} B")
        return out

    def to_dict(self) -> dict:
        return {
            "conv_macs": self.conv_macs, "frame_macs": self.frame_macs,
            "teacher_conv_macs": self.teacher_conv_macs,
            "teacher_frame_macs": self.teacher_frame_macs,
            "conv_macs_ratio": self.conv_macs_ratio, "frame_macs_ratio": self.frame_macs_ratio,
            "weight_bytes": self.weight_bytes, "stream_bytes": self.stream_bytes,
            "frames": self.frames, "obs_stride": self.obs_stride,
            "limits": {"frame_macs_ratio": MAX_FRAME_MACS_RATIO, "weight_bytes": MAX_WEIGHT_BYTES,
                       "stream_bytes": MAX_STREAM_BYTES},
        }


def budget(arch: Architecture, obs_stride: int, frames: int = BUDGET_FRAMES,
           teacher: Architecture = TEACHER) -> Budget:
    """`arch`'s figures; the teacher's per-frame cost is counted at the same context."""
    return Budget(
        conv_macs=conv_macs(arch), frame_macs=frame_macs(arch, frames),
        teacher_conv_macs=conv_macs(teacher), teacher_frame_macs=frame_macs(teacher, frames),
        weight_bytes=4 * weight_values(arch),
        stream_bytes=4 * stream_values(arch, frames, obs_stride),
        frames=frames, obs_stride=obs_stride,
    )

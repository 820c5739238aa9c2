//! Hand-written CPU kernels for the network's hot operations on burn's `flex` backend, each
//! with its own backward pass (a burn backend extension): the 3x3 and 1x1 convolutions, the
//! ConvLSTM state update, the encoder's ReLU + 2x2 max-pooling, and the decoders' data
//! movements (nearest-neighbour doubling, the transposed convolution's shifted patches and
//! phase interleaving). Other backends (`cuda`, `wgpu`) keep burn's own operations
//! ([`supported`] decides).
//!
//! Why: composed from burn's tensor operations, a 3x3 convolution as im2col + matmul spent most
//! of a training step outside the multiplications. The nine shifted slices and their `cat` are
//! copied forward and scattered back one zero-filled tensor each; the weight gradient multiplies
//! by a lazily transposed patch matrix, which gemm packs element by element (5x slower than the
//! same product on contiguous operands, measured). Here the forward builds the patch matrix in
//! one pass and keeps it, and the backward is three gemm calls on contiguous operands plus one
//! col2im pass. The cell and the pooling replace a dozen element-wise passes (and burn's
//! pooling with indices) by one pass each way. The README's speed section has the profile.
//!
//! Layouts are PyTorch's: activations `[batch, channels, height, width]`, weights
//! `[out, in, k, k]`, so the weight is already the `[out, in * k * k]` matrix that multiplies
//! patches whose rows run over (input channel, kernel row, kernel column).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Flex, backend_extension};
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

/// Custom operations of the INFER networks.
#[backend_extension(Flex, Autodiff)]
pub trait InferOps: Backend {
    /// A stride-1 "same" convolution with a 1x1 or 3x3 kernel (zero padding 0 or 1) and bias.
    fn conv_same(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The ConvLSTM state update from the gate pre-activations `[b, 4h, H, W]` (order i, f, o,
    /// g) and the cell state `[b, h, H, W]`: `[h', c']` stacked along channels, `[b, 2h, H, W]`.
    fn lstm_cell(gates: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self>;
    /// `max_pool_2x2(relu(x))` for `x` `[b, c, H, W]` with even `H` and `W`: `[b, c, H/2, W/2]`.
    fn relu_max_pool2(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// Nearest-neighbour doubling, `[b, c, H, W]` to `[b, c, 2H, 2W]`.
    fn nearest_double(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The transposed convolution's patches: `x` `[b, c, H, W]` and its shifts by one column,
    /// one row and both (zero beyond the last row and column), stacked along channels in that
    /// order and flattened: `[b, 4c, H * W]`.
    fn deconv_patches(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The transposed convolution's four output phases `[b, 4o, H * W]` (phase-major: rows
    /// `(0,0), (0,1), (1,0), (1,1)` of `(row, col) mod 2`, then channels) interleaved into the
    /// image `[b, o, 2H, 2W]`; `H` and `W` are given, the flattened input does not know them.
    fn interleave_phases(y: FloatTensor<Self>, height: usize, width: usize) -> FloatTensor<Self>;
}

/// Whether the kernels here apply: tensors on the `flex` device, with or without autodiff.
pub fn supported(device: &Device) -> bool {
    *device == Device::flex() || *device == Device::flex().autodiff()
}

/// [`InferOps::lstm_cell`] on high-level tensors: `(h', c')` from the gates `[b, 4h, H, W]` and
/// the cell state `[b, h, H, W]`. Only for [`supported`] devices.
pub fn lstm_cell(gates: Tensor<4>, c: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
    let [b, h, height, width] = c.dims();
    let out = <burn::backend::Dispatch as InferOps>::lstm_cell(gates.into_dispatch(), c.into_dispatch());
    let out = Tensor::<4>::from_dispatch(out);
    (out.clone().slice([0..b, 0..h, 0..height, 0..width]), out.slice([0..b, h..2 * h, 0..height, 0..width]))
}

/// [`InferOps::relu_max_pool2`] on high-level tensors: the encoder's `pool(relu(conv))` in one
/// pass (ReLU and max commute), its backward routing each gradient to the window's first
/// maximum as burn's and PyTorch's pooling do. Only for [`supported`] devices.
pub fn relu_max_pool2(x: Tensor<4>) -> Tensor<4> {
    Tensor::from_dispatch(<burn::backend::Dispatch as InferOps>::relu_max_pool2(x.into_dispatch()))
}

/// [`InferOps::nearest_double`] on high-level tensors: one pass (burn's expand-and-reshape
/// copies element by element through a strided iterator). Only for [`supported`] devices.
pub fn nearest_double(x: Tensor<4>) -> Tensor<4> {
    Tensor::from_dispatch(<burn::backend::Dispatch as InferOps>::nearest_double(x.into_dispatch()))
}

/// [`InferOps::deconv_patches`] on high-level tensors: one pass instead of a padding, four
/// slices and their concatenation (each a copy forward and a scatter into zeros backward).
/// Only for [`supported`] devices.
pub fn deconv_patches(x: Tensor<4>) -> Tensor<3> {
    Tensor::from_dispatch(<burn::backend::Dispatch as InferOps>::deconv_patches(x.into_dispatch()))
}

/// [`InferOps::interleave_phases`] on high-level tensors: one pass instead of a six-dimensional
/// permutation made contiguous. Only for [`supported`] devices.
pub fn interleave_phases(y: Tensor<3>, height: usize, width: usize) -> Tensor<4> {
    Tensor::from_dispatch(<burn::backend::Dispatch as InferOps>::interleave_phases(y.into_dispatch(), height, width))
}

/// [`InferOps::conv_same`] on high-level tensors (`x` `[b, c, h, w]`, `weight` `[o, c, k, k]`
/// with `k` 1 or 3, `bias` `[o]`); output `[b, o, h, w]`. Only for [`supported`] devices.
pub fn conv_same(x: Tensor<4>, weight: Tensor<4>, bias: Tensor<1>) -> Tensor<4> {
    let out = <burn::backend::Dispatch as InferOps>::conv_same(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
    );
    Tensor::from_dispatch(out)
}

impl InferOps for Flex {
    fn conv_same(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self> {
        conv_infer(&x, &weight, &bias)
    }

    fn lstm_cell(gates: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self> {
        lstm_step(&gates, &c)
    }

    fn relu_max_pool2(x: FloatTensor<Self>) -> FloatTensor<Self> {
        pool_forward(&x)
    }

    fn nearest_double(x: FloatTensor<Self>) -> FloatTensor<Self> {
        double_forward(&x)
    }

    fn deconv_patches(x: FloatTensor<Self>) -> FloatTensor<Self> {
        shifts_forward(&x)
    }

    fn interleave_phases(y: FloatTensor<Self>, height: usize, width: usize) -> FloatTensor<Self> {
        interleave_forward(&y, height, width)
    }
}

/// The output of an extension operation, with its backward `state` kept when a parent takes
/// gradients.
fn record<BO, S, C, const N: usize>(
    kind: OpsKind<BO, Flex, S, C, N>,
    state: S,
    out: FlexTensor,
) -> FloatTensor<Autodiff<Flex, C>>
where
    BO: Backward<Flex, N, State = S>,
    S: Clone + Send + std::fmt::Debug + 'static,
    C: CheckpointStrategy,
{
    match kind {
        OpsKind::Tracked(prep) => prep.finish(state, out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    }
}

/// What the backward pass needs: the patch matrices, the weight and the shapes.
#[derive(Clone, Debug)]
struct ConvState {
    /// `[b, c * k * k, h * w]` (for k = 1, the input itself).
    patches: FlexTensor,
    weight: FlexTensor,
    shape: ConvShape,
}

#[derive(Clone, Copy, Debug)]
struct ConvShape {
    batch: usize,
    cin: usize,
    cout: usize,
    height: usize,
    width: usize,
    kernel: usize,
}

impl ConvShape {
    fn rows(&self) -> usize {
        self.cin * self.kernel * self.kernel
    }
    fn pixels(&self) -> usize {
        self.height * self.width
    }
}

#[derive(Debug)]
struct ConvBackward;

impl Backward<Flex, 3> for ConvBackward {
    type State = ConvState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [x_node, w_node, b_node] = ops.parents;
        let (dx, dw, db) = conv_backward(&ops.state, &grad, x_node.is_some(), w_node.is_some(), b_node.is_some());
        if let (Some(node), Some(g)) = (x_node, dx) {
            grads.register::<Flex>(node.id, g);
        }
        if let (Some(node), Some(g)) = (w_node, dw) {
            grads.register::<Flex>(node.id, g);
        }
        if let (Some(node), Some(g)) = (b_node, db) {
            grads.register::<Flex>(node.id, g);
        }
    }
}

impl<C: CheckpointStrategy> InferOps for Autodiff<Flex, C> {
    fn conv_same(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = ConvBackward.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful();
        let (out, state) = conv_forward(x.primitive(), weight.primitive(), bias.primitive());
        record(prep, state, out)
    }

    fn relu_max_pool2(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = PoolBackward.prepare::<C>([x.node()]).compute_bound().stateful();
        let out = pool_forward(x.primitive());
        record(prep, x.primitive().clone(), out)
    }

    fn lstm_cell(gates: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = LstmBackward.prepare::<C>([gates.node(), c.node()]).compute_bound().stateful();
        let (out, state) = lstm_forward(gates.primitive(), c.primitive());
        record(prep, state, out)
    }

    fn nearest_double(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = Moved(Movement::Double).prepare::<C>([x.node()]).compute_bound().stateful();
        let out = double_forward(x.primitive());
        record(prep, dims4(x.primitive()), out)
    }

    fn deconv_patches(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = Moved(Movement::Shifts).prepare::<C>([x.node()]).compute_bound().stateful();
        let out = shifts_forward(x.primitive());
        record(prep, dims4(x.primitive()), out)
    }

    fn interleave_phases(y: FloatTensor<Self>, height: usize, width: usize) -> FloatTensor<Self> {
        let prep = Moved(Movement::Interleave).prepare::<C>([y.node()]).compute_bound().stateful();
        let out = interleave_forward(y.primitive(), height, width);
        let [b, o, _, _] = dims4(&out);
        record(prep, [b, o, height, width], out)
    }
}

/// The data-movement operations, whose backward passes are their adjoints.
#[derive(Clone, Copy, Debug)]
enum Movement {
    Double,
    Shifts,
    Interleave,
}

/// The backward pass of a [`Movement`]; its state is the shape `[b, c, H, W]` of the smaller
/// image (the input of doubling and shifting, the output of interleaving at half size).
#[derive(Debug)]
struct Moved(Movement);

impl Backward<Flex, 1> for Moved {
    type State = [usize; 4];

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        if let [Some(node)] = ops.parents {
            let dx = match self.0 {
                Movement::Double => double_backward(&grad, ops.state),
                Movement::Shifts => shifts_backward(&grad, ops.state),
                Movement::Interleave => interleave_backward(&grad, ops.state),
            };
            grads.register::<Flex>(node.id, dx);
        }
    }
}

fn double_forward(x: &FlexTensor) -> FlexTensor {
    let [b, c, h, w] = dims4(x);
    let data = f32_data(x);
    let mut out = vec![0.0f32; b * c * 4 * h * w];
    out.par_chunks_mut(4 * h * w).zip(data.par_chunks(h * w)).for_each(|(o, plane)| {
        for (i, row) in plane.chunks(w).enumerate() {
            let (top, bottom) = o[2 * i * 2 * w..(2 * i + 2) * 2 * w].split_at_mut(2 * w);
            for (j, v) in row.iter().enumerate() {
                top[2 * j] = *v;
                top[2 * j + 1] = *v;
            }
            bottom.copy_from_slice(top);
        }
    });
    tensor(out, [b, c, 2 * h, 2 * w])
}

/// Each cell's gradient: the sum of its four copies' (row pairs added first, then column pairs).
fn double_backward(grad: &FlexTensor, [b, c, h, w]: [usize; 4]) -> FlexTensor {
    let g = f32_data(grad);
    let mut dx = vec![0.0f32; b * c * h * w];
    dx.par_chunks_mut(h * w).zip(g.par_chunks(4 * h * w)).for_each(|(d, plane)| {
        for (i, row) in d.chunks_mut(w).enumerate() {
            let (top, bottom) =
                (&plane[2 * i * 2 * w..(2 * i + 1) * 2 * w], &plane[(2 * i + 1) * 2 * w..(2 * i + 2) * 2 * w]);
            for (j, v) in row.iter_mut().enumerate() {
                *v = (top[2 * j] + bottom[2 * j]) + (top[2 * j + 1] + bottom[2 * j + 1]);
            }
        }
    });
    tensor(dx, [b, c, h, w])
}

/// Shift `s` (0: none, 1: one column, 2: one row, 3: both) as (rows, columns).
const SHIFTS: [(usize, usize); 4] = [(0, 0), (0, 1), (1, 0), (1, 1)];

fn shifts_forward(x: &FlexTensor) -> FlexTensor {
    let [b, c, h, w] = dims4(x);
    let n = h * w;
    let data = f32_data(x);
    let mut out = vec![0.0f32; b * 4 * c * n];
    // Plane (image, shift, channel) of the output reads plane (image, channel) of the input.
    out.par_chunks_mut(n).enumerate().for_each(|(p, o)| {
        let (image, s, ch) = (p / (4 * c), p / c % 4, p % c);
        let plane = &data[(image * c + ch) * n..(image * c + ch + 1) * n];
        let (di, dj) = SHIFTS[s];
        for i in 0..h - di {
            let src = &plane[(i + di) * w + dj..(i + di + 1) * w];
            o[i * w..i * w + w - dj].copy_from_slice(src);
        }
    });
    tensor(out, [b, 4 * c, n])
}

fn shifts_backward(grad: &FlexTensor, [b, c, h, w]: [usize; 4]) -> FlexTensor {
    let n = h * w;
    let g = f32_data(grad);
    let mut dx = vec![0.0f32; b * c * n];
    dx.par_chunks_mut(n).enumerate().for_each(|(p, d)| {
        let (image, ch) = (p / c, p % c);
        for (s, (di, dj)) in SHIFTS.into_iter().enumerate() {
            let plane = &g[((image * 4 + s) * c + ch) * n..((image * 4 + s) * c + ch + 1) * n];
            for i in 0..h - di {
                let dst = &mut d[(i + di) * w + dj..(i + di + 1) * w];
                dst.iter_mut().zip(&plane[i * w..i * w + w - dj]).for_each(|(a, v)| *a += v);
            }
        }
    });
    tensor(dx, [b, c, h, w])
}

fn interleave_forward(y: &FlexTensor, h: usize, w: usize) -> FlexTensor {
    let s = y.layout().shape();
    let (b, rows, n) = (s[0], s[1], s[2]);
    assert!(rows % 4 == 0 && n == h * w, "interleave_phases: [b, 4o, {h} * {w}], got {s:?}");
    let o = rows / 4;
    let data = f32_data(y);
    let mut out = vec![0.0f32; b * o * 4 * n];
    out.par_chunks_mut(4 * n).enumerate().for_each(|(p, plane)| {
        let (image, ch) = (p / o, p % o);
        for (phase, (pi, pj)) in SHIFTS.into_iter().enumerate() {
            let src = &data[((image * 4 + phase) * o + ch) * n..((image * 4 + phase) * o + ch + 1) * n];
            for i in 0..h {
                let row = &mut plane[(2 * i + pi) * 2 * w..(2 * i + pi + 1) * 2 * w];
                for j in 0..w {
                    row[2 * j + pj] = src[i * w + j];
                }
            }
        }
    });
    tensor(out, [b, o, 2 * h, 2 * w])
}

fn interleave_backward(grad: &FlexTensor, [b, o, h, w]: [usize; 4]) -> FlexTensor {
    let n = h * w;
    let g = f32_data(grad);
    let mut dy = vec![0.0f32; b * 4 * o * n];
    dy.par_chunks_mut(n).enumerate().for_each(|(p, d)| {
        let (image, phase, ch) = (p / (4 * o), p / o % 4, p % o);
        let (pi, pj) = SHIFTS[phase];
        let plane = &g[(image * o + ch) * 4 * n..(image * o + ch + 1) * 4 * n];
        for i in 0..h {
            let row = &plane[(2 * i + pi) * 2 * w..(2 * i + pi + 1) * 2 * w];
            for j in 0..w {
                d[i * w + j] = row[2 * j + pj];
            }
        }
    });
    tensor(dy, [b, 4 * o, n])
}

#[derive(Debug)]
struct PoolBackward;

impl Backward<Flex, 1> for PoolBackward {
    /// The pooled input (a reference to the convolution's output, not a copy).
    type State = FlexTensor;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        if let [Some(node)] = ops.parents {
            grads.register::<Flex>(node.id, pool_backward(&ops.state, &grad));
        }
    }
}

/// The window's first maximum as (offset in the 2x2 window: 0 top-left .. 3 bottom-right, value).
#[inline(always)]
fn window_max(plane: &[f32], w: usize, i: usize, j: usize) -> (usize, f32) {
    let (r0, r1) = (2 * i * w + 2 * j, (2 * i + 1) * w + 2 * j);
    let cand = [plane[r0], plane[r0 + 1], plane[r1], plane[r1 + 1]];
    let mut best = (0, cand[0]);
    for (k, v) in cand.into_iter().enumerate().skip(1) {
        if v > best.1 {
            best = (k, v);
        }
    }
    best
}

fn pool_forward(x: &FlexTensor) -> FlexTensor {
    let [b, c, h, w] = dims4(x);
    assert!(h % 2 == 0 && w % 2 == 0, "relu_max_pool2: even height and width, got {h} x {w}");
    let (oh, ow) = (h / 2, w / 2);
    let data = f32_data(x);
    let mut out = vec![0.0f32; b * c * oh * ow];
    out.par_chunks_mut(oh * ow).zip(data.par_chunks(h * w)).for_each(|(o, plane)| {
        for i in 0..oh {
            for j in 0..ow {
                o[i * ow + j] = window_max(plane, w, i, j).1.max(0.0);
            }
        }
    });
    tensor(out, [b, c, oh, ow])
}

fn pool_backward(x: &FlexTensor, grad: &FlexTensor) -> FlexTensor {
    let [b, c, h, w] = dims4(x);
    let (oh, ow) = (h / 2, w / 2);
    let data = f32_data(x);
    let g = f32_data(grad);
    let mut dx = vec![0.0f32; b * c * h * w];
    dx.par_chunks_mut(h * w).zip(data.par_chunks(h * w)).zip(g.par_chunks(oh * ow)).for_each(|((d, plane), g)| {
        for i in 0..oh {
            for j in 0..ow {
                let (k, v) = window_max(plane, w, i, j);
                // ReLU passes no gradient where the window's maximum is not positive.
                if v > 0.0 {
                    d[(2 * i + k / 2) * w + 2 * j + k % 2] = g[i * ow + j];
                }
            }
        }
    });
    tensor(dx, [b, c, h, w])
}

/// What the cell's backward pass needs: the activated gates `[b, 4h, H, W]` (σi, σf, σo,
/// tanh g), the previous cell state and `tanh(c')`.
#[derive(Clone, Debug)]
struct LstmState {
    activated: FlexTensor,
    c: FlexTensor,
    tanh_c: FlexTensor,
}

#[derive(Debug)]
struct LstmBackward;

impl Backward<Flex, 2> for LstmBackward {
    type State = LstmState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [g_node, c_node] = ops.parents;
        let (d_gates, d_c) = lstm_backward(&ops.state, &grad, c_node.is_some());
        if let Some(node) = g_node {
            grads.register::<Flex>(node.id, d_gates);
        }
        if let (Some(node), Some(d)) = (c_node, d_c) {
            grads.register::<Flex>(node.id, d);
        }
    }
}

/// `e^x` to within 2.5e-7 relative for |x| < 87 (clamped beyond), branch-free so that loops
/// over slices vectorise: `e^x = 2^n · e^r` with `n` the nearest integer of `x log2 e`,
/// `r = x - n ln 2` computed in two parts (Cody and Waite: `ln 2` split so that `n · LN2_HI`
/// is exact), `e^r` (|r| <= ln 2 / 2) from its degree-7 Taylor polynomial and `2^n` built in
/// the exponent bits. libm's scalar `expf`/`tanhf` calls were a tenth of a training step.
#[inline(always)]
fn exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest by the 1.5 * 2^23 trick: `f32::round` is a libm call on baseline x86-64
    // and would keep the loop scalar.
    const ROUND: f32 = 12_582_912.0;
    let n = (x * std::f32::consts::LOG2_E + ROUND) - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

#[inline(always)]
fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// Elements per parallel task of the element-wise kernels (big enough to amortise rayon's
/// hand-off, small enough to split one image's planes across both cores).
const CHUNK: usize = 8192;

/// One chunk of the cell's inputs: the gate pre-activations and the previous cell state.
struct CellIn<'a> {
    i: &'a [f32],
    f: &'a [f32],
    o: &'a [f32],
    g: &'a [f32],
    c: &'a [f32],
}

/// The training cell on one chunk: `[σi, σf, σo, tanh g, h', c', tanh c']`. Every slice is cut
/// to one length, so the loop has no bounds checks and vectorises.
#[inline(always)]
fn cell_train(x: CellIn<'_>, out: [&mut [f32]; 7]) {
    let len = x.i.len();
    let [si, sf, so, tg, h, cn, tc] = out.map(|o| &mut o[..len]);
    let (xf, xo, xg, cp) = (&x.f[..len], &x.o[..len], &x.g[..len], &x.c[..len]);
    for j in 0..len {
        si[j] = sigmoid(x.i[j]);
        sf[j] = sigmoid(xf[j]);
        so[j] = sigmoid(xo[j]);
        tg[j] = tanh(xg[j]);
        let c_new = sf[j] * cp[j] + si[j] * tg[j];
        let t = tanh(c_new);
        cn[j] = c_new;
        tc[j] = t;
        h[j] = so[j] * t;
    }
}

/// The inference cell on one chunk: `h'` and `c'` only, by the same expressions as
/// [`cell_train`], so both give the same bits.
#[inline(always)]
fn cell_step(x: CellIn<'_>, h: &mut [f32], cn: &mut [f32]) {
    let len = h.len();
    let (xi, xf, xo, xg, cp, cn) = (&x.i[..len], &x.f[..len], &x.o[..len], &x.g[..len], &x.c[..len], &mut cn[..len]);
    for j in 0..len {
        let c_new = sigmoid(xf[j]) * cp[j] + sigmoid(xi[j]) * tanh(xg[j]);
        cn[j] = c_new;
        h[j] = sigmoid(xo[j]) * tanh(c_new);
    }
}

/// The cell's backward pass on one chunk, from `[σi, σf, σo, tanh g, dh', dc', c, tanh c']` to
/// `[di, df, do, dg, dc]`.
#[inline(always)]
fn cell_backward(x: [&[f32]; 8], out: [&mut [f32]; 5]) {
    let len = out[0].len();
    let [si, sf, so, tg, dh, dcn, cb, tc] = x.map(|v| &v[..len]);
    let [di, df, d_o, dgg, dc] = out.map(|o| &mut o[..len]);
    for j in 0..len {
        let dc_total = dcn[j] + dh[j] * so[j] * (1.0 - tc[j] * tc[j]);
        d_o[j] = dh[j] * tc[j] * so[j] * (1.0 - so[j]);
        di[j] = dc_total * tg[j] * si[j] * (1.0 - si[j]);
        dgg[j] = dc_total * si[j] * (1.0 - tg[j] * tg[j]);
        df[j] = dc_total * cb[j] * sf[j] * (1.0 - sf[j]);
        dc[j] = dc_total * sf[j];
    }
}

/// `$name` runs `$kernel` compiled for AVX-512 where the CPU has it (16 lanes where the
/// baseline x86-64 target has SSE2's 4; the cell's exponentials were a tenth of a scoring run),
/// as it is elsewhere. The arithmetic is the same IEEE operations either way (no fused
/// multiply-adds: Rust never contracts), so the bits are the same (tested). A closure handed
/// to a `#[target_feature]` function is not compiled with its features, hence one wrapper each.
macro_rules! wide {
    ($name:ident = $kernel:ident($($arg:ident: $ty:ty),*)) => {
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) {
                    $kernel($($arg),*)
                }
                // SAFETY: the one requirement of calling a function compiled for AVX-512F is
                // a CPU that has it, detected just above.
                #[allow(unsafe_code)]
                unsafe {
                    avx512($($arg),*)
                };
                return;
            }
            $kernel($($arg),*)
        }
    };
}

wide!(train_chunk = cell_train(x: CellIn<'_>, out: [&mut [f32]; 7]));
wide!(step_chunk = cell_step(x: CellIn<'_>, h: &mut [f32], cn: &mut [f32]));
wide!(backward_chunk = cell_backward(x: [&[f32]; 8], out: [&mut [f32]; 5]));

/// Activations, `c'`, `h'` and `tanh(c')`, in parallel over chunks of each image's planes.
fn lstm_forward(gates: &FlexTensor, c: &FlexTensor) -> (FlexTensor, LstmState) {
    let [batch, hidden, height, width] = dims4(c);
    let m = hidden * height * width;
    assert_eq!(dims4(gates), [batch, 4 * hidden, height, width], "lstm_cell: gates must be [b, 4h, H, W]");
    let g = f32_data(gates);
    let c_prev = f32_data(c);
    let mut activated = vec![0.0f32; batch * 4 * m];
    let mut out = vec![0.0f32; batch * 2 * m];
    let mut tanh_c = vec![0.0f32; batch * m];
    for b in 0..batch {
        let gb = &g[b * 4 * m..(b + 1) * 4 * m];
        let cb = &c_prev[b * m..(b + 1) * m];
        let act = &mut activated[b * 4 * m..(b + 1) * 4 * m];
        let (si, rest) = act.split_at_mut(m);
        let (sf, rest) = rest.split_at_mut(m);
        let (so, tg) = rest.split_at_mut(m);
        let (h_out, c_out) = out[b * 2 * m..(b + 1) * 2 * m].split_at_mut(m);
        let tc = &mut tanh_c[b * m..(b + 1) * m];
        (
            si.par_chunks_mut(CHUNK),
            sf.par_chunks_mut(CHUNK),
            so.par_chunks_mut(CHUNK),
            tg.par_chunks_mut(CHUNK),
            h_out.par_chunks_mut(CHUNK),
            c_out.par_chunks_mut(CHUNK),
            tc.par_chunks_mut(CHUNK),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(k, (si, sf, so, tg, h, cn, tc))| {
                let at = |gate: usize| &gb[gate * m + k * CHUNK..gate * m + k * CHUNK + si.len()];
                let (xi, xf, xo, xg) = (at(0), at(1), at(2), at(3));
                let cp = &cb[k * CHUNK..k * CHUNK + si.len()];
                train_chunk(CellIn { i: xi, f: xf, o: xo, g: xg, c: cp }, [si, sf, so, tg, h, cn, tc]);
            });
    }
    let state = LstmState {
        activated: tensor(activated, [batch, 4 * hidden, height, width]),
        c: c.to_contiguous(),
        tanh_c: tensor(tanh_c, [batch, hidden, height, width]),
    };
    (tensor(out, [batch, 2 * hidden, height, width]), state)
}

/// [`lstm_forward`] without keeping what a backward pass would need: inference (a rollout
/// step) writes `[h', c']` only, a third of the memory traffic.
fn lstm_step(gates: &FlexTensor, c: &FlexTensor) -> FlexTensor {
    let [batch, hidden, height, width] = dims4(c);
    let m = hidden * height * width;
    assert_eq!(dims4(gates), [batch, 4 * hidden, height, width], "lstm_cell: gates must be [b, 4h, H, W]");
    let g = f32_data(gates);
    let c_prev = f32_data(c);
    let mut out = vec![0.0f32; batch * 2 * m];
    for (b, hc) in out.chunks_mut(2 * m).enumerate() {
        let gb = &g[b * 4 * m..(b + 1) * 4 * m];
        let cb = &c_prev[b * m..(b + 1) * m];
        let (h_out, c_out) = hc.split_at_mut(m);
        (h_out.par_chunks_mut(CHUNK), c_out.par_chunks_mut(CHUNK)).into_par_iter().enumerate().for_each(
            |(k, (h, cn))| {
                let at = |gate: usize| &gb[gate * m + k * CHUNK..gate * m + k * CHUNK + h.len()];
                let (xi, xf, xo, xg) = (at(0), at(1), at(2), at(3));
                let cp = &cb[k * CHUNK..k * CHUNK + h.len()];
                step_chunk(CellIn { i: xi, f: xf, o: xo, g: xg, c: cp }, h, cn);
            },
        );
    }
    tensor(out, [batch, 2 * hidden, height, width])
}

/// Gradients of the gate pre-activations and (when wanted) of the previous cell state, from the
/// gradient of `[h', c']`.
fn lstm_backward(state: &LstmState, grad: &FlexTensor, want_c: bool) -> (FlexTensor, Option<FlexTensor>) {
    let [batch, hidden, height, width] = dims4(&state.c);
    let m = hidden * height * width;
    let act = f32_data(&state.activated);
    let c_prev = f32_data(&state.c);
    let tanh_c = f32_data(&state.tanh_c);
    let grad = f32_data(grad);
    let mut d_gates = vec![0.0f32; batch * 4 * m];
    // Without a cell-state gradient, the kernel writes into a scratch buffer that is dropped.
    let mut d_c = vec![0.0f32; batch * m];
    for b in 0..batch {
        let a = &act[b * 4 * m..(b + 1) * 4 * m];
        let (si, sf, so, tg) = (&a[..m], &a[m..2 * m], &a[2 * m..3 * m], &a[3 * m..]);
        let (dh, dcn) = (&grad[b * 2 * m..b * 2 * m + m], &grad[b * 2 * m + m..(b + 1) * 2 * m]);
        let (cb, tc) = (&c_prev[b * m..(b + 1) * m], &tanh_c[b * m..(b + 1) * m]);
        let dg = &mut d_gates[b * 4 * m..(b + 1) * 4 * m];
        let (di, rest) = dg.split_at_mut(m);
        let (df, rest) = rest.split_at_mut(m);
        let (d_o, dgg) = rest.split_at_mut(m);
        let dc = &mut d_c[b * m..(b + 1) * m];
        (
            di.par_chunks_mut(CHUNK),
            df.par_chunks_mut(CHUNK),
            d_o.par_chunks_mut(CHUNK),
            dgg.par_chunks_mut(CHUNK),
            dc.par_chunks_mut(CHUNK),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(k, (di, df, d_o, dgg, dc))| {
                let r = k * CHUNK..k * CHUNK + di.len();
                let (si, sf, so, tg) = (&si[r.clone()], &sf[r.clone()], &so[r.clone()], &tg[r.clone()]);
                let (dh, dcn, cb, tc) = (&dh[r.clone()], &dcn[r.clone()], &cb[r.clone()], &tc[r]);
                backward_chunk([si, sf, so, tg, dh, dcn, cb, tc], [di, df, d_o, dgg, dc]);
            });
    }
    let d_c = want_c.then(|| tensor(d_c, [batch, hidden, height, width]));
    (tensor(d_gates, [batch, 4 * hidden, height, width]), d_c)
}

fn f32_data(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().expect("contiguous f32").to_vec()),
    }
}

fn tensor(values: Vec<f32>, shape: impl Into<Vec<usize>>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape.into()))
}

fn dims4(t: &FlexTensor) -> [usize; 4] {
    let s = t.layout().shape();
    [s[0], s[1], s[2], s[3]]
}

/// Writes the 3x3 patch matrix of the planes `x` `[c, h, w]` (one image, or a batch's images
/// one after another) into `patches` `[c * 9, h * w]` (row `c * 9 + ky * 3 + kx` holds plane
/// `c` shifted by `(ky - 1, kx - 1)`, zero outside).
fn im2col3(x: &[f32], c: usize, h: usize, w: usize, patches: &mut [f32]) {
    let n = h * w;
    patches.par_chunks_mut(9 * n).zip(x.par_chunks(n)).take(c).for_each(|(rows, plane)| im2col_plane(plane, w, rows));
}

/// The nine patch rows `rows` `[9, h * w]` of one plane `[h, w]` (see [`im2col3`]).
fn im2col_plane(plane: &[f32], w: usize, rows: &mut [f32]) {
    let n = plane.len();
    let h = n / w;
    for (tap, row) in rows.chunks_mut(n).enumerate() {
        let (dy, dx) = (tap / 3, tap % 3);
        for y in 0..h {
            let out = &mut row[y * w..(y + 1) * w];
            let sy = y + dy;
            if sy < 1 || sy > h {
                out.fill(0.0);
                continue;
            }
            let src = &plane[(sy - 1) * w..sy * w];
            // Output column x reads input column x + dx - 1.
            match dx {
                0 => {
                    out[0] = 0.0;
                    out[1..].copy_from_slice(&src[..w - 1]);
                }
                1 => out.copy_from_slice(src),
                _ => {
                    out[..w - 1].copy_from_slice(&src[1..]);
                    out[w - 1] = 0.0;
                }
            }
        }
    }
}

/// The adjoint of [`im2col3`]: sums a patch-matrix gradient `[c * 9, h * w]` back into the
/// planes' gradient `[c, h, w]` (overwritten).
fn col2im3(patches: &[f32], c: usize, h: usize, w: usize, x: &mut [f32]) {
    let n = h * w;
    x.par_chunks_mut(n).zip(patches.par_chunks(9 * n)).take(c).for_each(|(plane, rows)| {
        plane.fill(0.0);
        for (tap, row) in rows.chunks(n).enumerate() {
            let (dy, dx) = (tap / 3, tap % 3);
            for y in 0..h {
                let sy = y + dy;
                if sy < 1 || sy > h {
                    continue;
                }
                let src = &row[y * w..(y + 1) * w];
                let dst = &mut plane[(sy - 1) * w..sy * w];
                let (d, s) = match dx {
                    0 => (&mut dst[..w - 1], &src[1..]),
                    1 => (&mut dst[..], src),
                    _ => (&mut dst[1..], &src[..w - 1]),
                };
                d.iter_mut().zip(s).for_each(|(a, b)| *a += b);
            }
        }
    });
}

/// `dst = lhs · rhs` for row-major `[m, k]`, `[k, n]`, `[m, n]`, through the `gemm` crate
/// (the kernels burn's `flex` backend multiplies with).
#[allow(unsafe_code)]
pub(crate) fn gemm_row_major(m: usize, k: usize, n: usize, lhs: &[f32], rhs: &[f32], dst: &mut [f32], threads: usize) {
    assert!(lhs.len() == m * k && rhs.len() == k * n && dst.len() == m * n, "GEMM operand sizes");
    let parallelism = if threads > 1 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    // SAFETY: the three slices are live, non-overlapping (`dst` is borrowed mutably) and hold
    // exactly m*k, k*n and m*n elements (asserted); the strides describe their row-major
    // layout (row stride the row length, column stride 1), so every access is in bounds.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            1,
            k as isize,
            rhs.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// The training convolution: the output and what its backward pass needs (the patch matrices).
fn conv_forward(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor) -> (FlexTensor, ConvState) {
    let kept = weight.to_contiguous();
    let (shape, x_data, weight, bias) = conv_operands(x, weight, bias);
    let (rows, n) = (shape.rows(), shape.pixels());
    let mut y = vec![0.0f32; shape.batch * shape.cout * n];
    let patches = if shape.kernel == 1 {
        conv_images(&shape, &x_data, &weight, &bias, None, &mut y);
        x.to_contiguous().reshape([shape.batch, rows, n].into())
    } else {
        let mut p = vec![0.0f32; shape.batch * rows * n];
        conv_images(&shape, &x_data, &weight, &bias, Some(&mut p), &mut y);
        tensor(p, [shape.batch, rows, n])
    };
    let out = tensor(y, [shape.batch, shape.cout, shape.height, shape.width]);
    (out, ConvState { patches, weight: kept, shape })
}

/// The inference convolution: each image's patches live only while its product runs (a
/// thread's scratch buffer, reused), so they stay in cache and nothing is allocated per call.
fn conv_infer(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor) -> FlexTensor {
    let (shape, x_data, weight, bias) = conv_operands(x, weight, bias);
    let mut y = vec![0.0f32; shape.batch * shape.cout * shape.pixels()];
    conv_images(&shape, &x_data, &weight, &bias, None, &mut y);
    tensor(y, [shape.batch, shape.cout, shape.height, shape.width])
}

type Operands<'a> = (ConvShape, std::borrow::Cow<'a, [f32]>, std::borrow::Cow<'a, [f32]>, std::borrow::Cow<'a, [f32]>);

fn conv_operands<'a>(x: &'a FlexTensor, weight: &'a FlexTensor, bias: &'a FlexTensor) -> Operands<'a> {
    let [batch, cin, height, width] = dims4(x);
    let [cout, wcin, kh, kw] = dims4(weight);
    assert!(wcin == cin && kh == kw && (kh == 1 || kh == 3), "conv_same: 1x1 or 3x3 kernels over {cin} channels");
    (ConvShape { batch, cin, cout, height, width, kernel: kh }, f32_data(x), f32_data(weight), f32_data(bias))
}

/// Multiply-adds from which a single product is worth splitting over threads (burn's `flex`
/// threshold, 192^3).
const PARALLEL_GEMM_OPS: usize = 192 * 192 * 192;

thread_local! {
    /// A thread's patch matrix for [`conv_infer`]: grown to the largest image it has seen and
    /// overwritten whole by every use (so never cleared).
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `y_b = W · P_b + bias` for every image `b` of `x` (`[b, cin, h, w]`, flat): `P_b` the image
/// itself for a 1x1 kernel, its 3x3 patch matrix otherwise, written into `keep` (the whole
/// batch's, for a backward pass) or into the thread's scratch buffer.
///
/// Why per image: a batch's patch matrices, built all at once and multiplied afterwards, are
/// several times the cache (150 MB for 32 rollouts of the 128 x 128 network's first skip), so
/// the product read them back from memory; built and multiplied one image at a time, in
/// parallel over images, each stays in its core's cache. A single image is built and
/// multiplied with both cores instead. The arithmetic (one gemm call per image, then the bias)
/// is the same either way, and the same as burn's batched matmul and add: the same bits.
fn conv_images(s: &ConvShape, x: &[f32], weight: &[f32], bias: &[f32], keep: Option<&mut [f32]>, y: &mut [f32]) {
    let (rows, n) = (s.rows(), s.pixels());
    // Products below burn's threshold for a parallel gemm run on one thread, as burn runs them.
    let threads = if s.cout * rows * n >= PARALLEL_GEMM_OPS { crate::cpu::compute_threads() } else { 1 };
    let image = |xb: &[f32], pb: Option<&mut [f32]>, yb: &mut [f32], threads: usize| {
        let product = |p: &[f32], yb: &mut [f32]| {
            gemm_row_major(s.cout, rows, n, weight, p, yb, threads);
            for (row, b) in yb.chunks_mut(n).zip(bias) {
                row.iter_mut().for_each(|v| *v += b);
            }
        };
        match (s.kernel, pb) {
            (1, _) => product(xb, yb),
            (_, Some(pb)) => {
                fill_patches(xb, s, pb, threads);
                product(pb, yb);
            }
            (_, None) => {
                // Taken out while in use, so a task that rayon runs on this thread meanwhile
                // (a parallel fill or product waits by working) finds it empty and allocates.
                let mut scratch = SCRATCH.with(|cell| std::mem::take(&mut *cell.borrow_mut()));
                if scratch.len() < rows * n {
                    scratch.resize(rows * n, 0.0);
                }
                fill_patches(xb, s, &mut scratch[..rows * n], threads);
                product(&scratch[..rows * n], yb);
                SCRATCH.with(|cell| *cell.borrow_mut() = scratch);
            }
        }
    };
    if s.batch == 1 {
        image(x, keep, y, threads);
        return;
    }
    match keep {
        Some(p) => x
            .par_chunks(s.cin * n)
            .zip(y.par_chunks_mut(s.cout * n))
            .zip(p.par_chunks_mut(rows * n))
            .for_each(|((xb, yb), pb)| image(xb, Some(pb), yb, 1)),
        None => x.par_chunks(s.cin * n).zip(y.par_chunks_mut(s.cout * n)).for_each(|(xb, yb)| image(xb, None, yb, 1)),
    }
}

/// The 3x3 patches of one image, its planes in parallel when `threads` > 1.
fn fill_patches(xb: &[f32], s: &ConvShape, pb: &mut [f32], threads: usize) {
    if threads > 1 {
        im2col3(xb, s.cin, s.height, s.width, pb);
    } else {
        for (rows, plane) in pb.chunks_mut(9 * s.pixels()).zip(xb.chunks(s.pixels())) {
            im2col_plane(plane, s.width, rows);
        }
    }
}

fn conv_backward(
    state: &ConvState,
    grad: &FlexTensor,
    want_x: bool,
    want_w: bool,
    want_b: bool,
) -> (Option<FlexTensor>, Option<FlexTensor>, Option<FlexTensor>) {
    let s = state.shape;
    let (rows, n) = (s.rows(), s.pixels());
    let g = grad.to_contiguous().reshape([s.batch, s.cout, n].into());

    let db = want_b.then(|| {
        let per_row = Flex::float_sum_dim(g.clone(), 2); // [b, o, 1]
        Flex::float_sum_dim(per_row, 0).reshape([s.cout].into())
    });

    // dW [o, rows] = Σ_b G_b · P_b^T. gemm is fast when the long pixel dimension is contiguous
    // in both operands, so it runs as dW^T = P_b · G_b^T with G_b transposed into place first.
    let dw = want_w.then(|| {
        let gt = g.transpose(1, 2).to_contiguous(); // [b, n, o]
        let dwt = Flex::float_matmul(state.patches.clone(), gt); // [b, rows, o]
        let dwt = Flex::float_sum_dim(dwt, 0).reshape([rows, s.cout].into());
        dwt.transpose(0, 1).to_contiguous().reshape([s.cout, s.cin, s.kernel, s.kernel].into())
    });

    // dP_b [rows, n] = W^T · G_b, then back onto the image (col2im; the identity for 1x1).
    let dx = want_x.then(|| {
        let wt = state.weight.reshape([1, s.cout, rows].into()).transpose(1, 2); // [1, rows, o]
        let dp = Flex::float_matmul(wt, g.clone()); // [b, rows, n]
        if s.kernel == 1 {
            return dp.reshape([s.batch, s.cin, s.height, s.width].into());
        }
        let dp_data = f32_data(&dp);
        let mut dx = vec![0.0f32; s.batch * s.cin * n];
        col2im3(&dp_data, s.batch * s.cin, s.height, s.width, &mut dx);
        tensor(dx, [s.batch, s.cin, s.height, s.width])
    });
    (dx, dw, db)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Distribution;

    fn max_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        (a - b).abs().max().into_scalar()
    }

    #[test]
    fn the_fused_relu_pooling_and_its_gradient_equal_burns() {
        use burn::nn::pool::MaxPool2dConfig;
        use burn::tensor::activation::relu;
        let device = Device::flex().autodiff();
        // Integer-valued inputs make ties (and all-negative windows) common.
        let x = (Tensor::<4>::random([2, 3, 6, 8], Distribution::Default, &device) * 6.0 - 3.0).round().require_grad();
        let w = Tensor::<4>::random([2, 3, 3, 4], Distribution::Default, &device);
        let ours = relu_max_pool2(x.clone());
        let theirs = MaxPool2dConfig::new([2, 2]).init().forward(relu(x.clone()));
        assert_eq!(max_diff(ours.clone(), theirs.clone()), 0.0);
        let g1 = (ours * w.clone()).sum().backward();
        let g2 = (theirs * w).sum().backward();
        let grad = |g| Tensor::<4>::from_inner(x.grad(g).unwrap());
        assert_eq!(max_diff(grad(&g1), grad(&g2)), 0.0);
    }

    #[test]
    fn the_fast_exponential_and_activations_are_accurate() {
        let (mut worst_exp, mut worst_act) = (0.0f64, 0.0f64);
        for i in -200_000..=200_000 {
            let x = i as f32 * 4.3e-4; // -86 .. 86
            let want = (x as f64).exp();
            worst_exp = worst_exp.max(((exp(x) as f64) - want).abs() / want);
            let x = x / 8.0; // activations over -10.75 .. 10.75
            let s = 1.0 / (1.0 + (-(x as f64)).exp());
            worst_act = worst_act.max((sigmoid(x) as f64 - s).abs()).max((tanh(x) as f64 - (x as f64).tanh()).abs());
        }
        assert!(worst_exp < 3e-7, "exp relative error {worst_exp}");
        assert!(worst_act < 3e-7, "activation absolute error {worst_act}");
        // Saturation without overflow or NaN far outside the range.
        assert!(sigmoid(-1e4) < 1e-37);
        assert_eq!((sigmoid(1e4), tanh(-1e4), tanh(1e4)), (1.0, -1.0, 1.0));
    }

    #[test]
    fn im2col_and_col2im_are_adjoint() {
        // <im2col(x), p> == <x, col2im(p)> for random x, p: the backward is the exact adjoint.
        let (c, h, w) = (3, 5, 4);
        let x: Vec<f32> = (0..c * h * w).map(|i| ((i * 37 % 11) as f32) - 5.0).collect();
        let p: Vec<f32> = (0..9 * c * h * w).map(|i| ((i * 13 % 7) as f32) - 3.0).collect();
        let mut px = vec![0.0; 9 * c * h * w];
        im2col3(&x, c, h, w, &mut px);
        let mut xp = vec![0.0; c * h * w];
        col2im3(&p, c, h, w, &mut xp);
        let lhs: f32 = px.iter().zip(&p).map(|(a, b)| a * b).sum();
        let rhs: f32 = x.iter().zip(&xp).map(|(a, b)| a * b).sum();
        assert_eq!(lhs, rhs);
    }

    #[test]
    fn the_fused_convolution_and_its_gradients_equal_burns() {
        let device = Device::flex().autodiff();
        for (batch, cin, cout, k, h, w) in [(2, 5, 16, 3, 12, 10), (1, 48, 128, 3, 8, 8), (3, 16, 16, 1, 6, 9)] {
            let conv = Conv2dConfig::new([cin, cout], [k, k])
                .with_padding(PaddingConfig2d::Explicit(k / 2, k / 2, k / 2, k / 2))
                .init(&device);
            let bias = Tensor::<1>::random([cout], Distribution::Default, &device).require_grad();
            let x = Tensor::<4>::random([batch, cin, h, w], Distribution::Default, &device).require_grad();
            let target = Tensor::<4>::random([batch, cout, h, w], Distribution::Default, &device);

            let ours = conv_same(x.clone(), conv.weight.val(), bias.clone());
            let mut reference = conv.clone();
            reference.bias = Some(burn::module::Param::from_tensor(bias.clone()));
            let theirs = reference.forward(x.clone());
            assert!(max_diff(ours.clone(), theirs.clone()) < 1e-4, "forward {cin}->{cout} k{k}");

            let g1 = (ours * target.clone()).sum().backward();
            let g2 = (theirs * target).sum().backward();
            let dx = |g| Tensor::<4>::from_inner(x.grad(g).unwrap());
            assert!(max_diff(dx(&g1), dx(&g2)) < 1e-3, "dx {cin}->{cout} k{k}");
            let dw1 = Tensor::<4>::from_inner(conv.weight.val().grad(&g1).unwrap());
            let dw2 = Tensor::<4>::from_inner(reference.weight.val().grad(&g2).unwrap());
            assert!(max_diff(dw1, dw2) < 1e-3, "dw {cin}->{cout} k{k}");
            let db1 = Tensor::<1>::from_inner(bias.grad(&g1).unwrap());
            let db2 = Tensor::<1>::from_inner(reference.bias.as_ref().unwrap().val().grad(&g2).unwrap());
            assert!(max_diff(db1, db2) < 1e-3, "db {cin}->{cout} k{k}");
        }
    }

    #[test]
    fn the_fused_lstm_cell_and_its_gradients_equal_the_composed_one() {
        use burn::tensor::activation::{sigmoid, tanh};
        let device = Device::flex().autodiff();
        let (b, h, height, width) = (2, 3, 4, 5);
        let gates =
            (Tensor::<4>::random([b, 4 * h, height, width], Distribution::Default, &device) * 6.0 - 3.0).require_grad();
        let c = Tensor::<4>::random([b, h, height, width], Distribution::Default, &device).require_grad();
        let (wh, wc) = (
            Tensor::<4>::random([b, h, height, width], Distribution::Default, &device),
            Tensor::<4>::random([b, h, height, width], Distribution::Default, &device),
        );

        let (h1, c1) = lstm_cell(gates.clone(), c.clone());
        let mut g = gates.clone().chunk(4, 1).into_iter();
        let (i, f, o, gg) = (g.next().unwrap(), g.next().unwrap(), g.next().unwrap(), g.next().unwrap());
        let c2 = sigmoid(f) * c.clone() + sigmoid(i) * tanh(gg);
        let h2 = sigmoid(o) * tanh(c2.clone());
        assert!(max_diff(h1.clone(), h2.clone()) < 1e-6 && max_diff(c1.clone(), c2.clone()) < 1e-6);

        let g1 = (h1 * wh.clone() + c1 * wc.clone()).sum().backward();
        let g2 = (h2 * wh + c2 * wc).sum().backward();
        let grad = |t: &Tensor<4>, g| Tensor::<4>::from_inner(t.grad(g).unwrap());
        assert!(max_diff(grad(&gates, &g1), grad(&gates, &g2)) < 1e-5);
        assert!(max_diff(grad(&c, &g1), grad(&c, &g2)) < 1e-5);
    }

    #[test]
    fn the_data_movements_and_their_gradients_equal_burns_composed_ones() {
        let device = Device::flex().autodiff();
        let (b, c, h, w) = (2, 3, 5, 4);
        let x = Tensor::<4>::random([b, c, h, w], Distribution::Default, &device).require_grad();
        let grad = |loss: Tensor<1>| Tensor::<4>::from_inner(x.grad(&loss.backward()).unwrap());

        // Doubling.
        let ours = nearest_double(x.clone());
        let theirs = x.clone().reshape([b, c, h, 1, w, 1]).expand([b, c, h, 2, w, 2]).reshape([b, c, 2 * h, 2 * w]);
        assert_eq!(max_diff(ours.clone(), theirs.clone()), 0.0);
        let wt = Tensor::<4>::random(ours.dims(), Distribution::Default, &device);
        let (g1, g2) = (grad((ours * wt.clone()).sum()), grad((theirs * wt).sum()));
        assert!(max_diff(g1, g2) < 1e-6);

        // The transposed convolution's shifted patches.
        let ours = deconv_patches(x.clone()).reshape([b, 4 * c, h, w]);
        let padded = x.clone().pad([(0, 1), (0, 1)], burn::tensor::ops::PadMode::Constant(0.0));
        let shift = |di: usize, dj: usize| padded.clone().slice([0..b, 0..c, di..di + h, dj..dj + w]);
        let theirs = Tensor::cat(vec![shift(0, 0), shift(0, 1), shift(1, 0), shift(1, 1)], 1);
        assert_eq!(max_diff(ours.clone(), theirs.clone()), 0.0);
        let wt = Tensor::<4>::random(ours.dims(), Distribution::Default, &device);
        let (g1, g2) = (grad((ours * wt.clone()).sum()), grad((theirs * wt).sum()));
        assert!(max_diff(g1, g2) < 1e-6);

        // Interleaving four phases of `o` = 3 channels: x's planes, scaled per phase, as
        // [b, 12, h * w]; built twice from x (one graph per backward pass) so the gradient
        // reaches x.
        let phases = || {
            Tensor::cat(vec![x.clone(), x.clone() * 2.0, x.clone() * 3.0, x.clone() * 4.0], 1).reshape([
                b,
                4 * c,
                h * w,
            ])
        };
        let ours = interleave_phases(phases(), h, w);
        let theirs = phases().reshape([b, 2, 2, c, h, w]).permute([0, 3, 4, 1, 5, 2]).reshape([b, c, 2 * h, 2 * w]);
        assert_eq!(max_diff(ours.clone(), theirs.clone()), 0.0);
        let wt = Tensor::<4>::random(ours.dims(), Distribution::Default, &device);
        let (g1, g2) = (grad((ours * wt.clone()).sum()), grad((theirs * wt).sum()));
        assert!(max_diff(g1, g2) < 1e-5);
    }

    #[test]
    fn the_wide_cell_kernels_give_the_baseline_kernels_bits() {
        // Large and small pre-activations (saturated gates too), an odd length (a vector tail).
        let len = 1001;
        let v = |seed: usize, scale: f32| -> Vec<f32> {
            (0..len).map(|i| (((i * 7919 + seed * 104_729) % 2000) as f32 / 1000.0 - 1.0) * scale).collect()
        };
        let (i, f, o, g, c) = (v(1, 30.0), v(2, 5.0), v(3, 90.0), v(4, 3.0), v(5, 2.0));
        let input = || CellIn { i: &i, f: &f, o: &o, g: &g, c: &c };
        let mut plain: [Vec<f32>; 7] = std::array::from_fn(|_| vec![0.0; len]);
        let mut wide: [Vec<f32>; 7] = std::array::from_fn(|_| vec![0.0; len]);
        cell_train(input(), plain.each_mut().map(|x| x.as_mut_slice()));
        train_chunk(input(), wide.each_mut().map(|x| x.as_mut_slice()));
        assert_eq!(plain, wide);
        let (mut h, mut cn) = (vec![0.0; len], vec![0.0; len]);
        step_chunk(input(), &mut h, &mut cn);
        assert_eq!((&h, &cn), (&plain[4], &plain[5]), "the step's h' and c' are the training cell's");
        let (dh, dc) = (v(6, 1.0), v(7, 1.0));
        let x = [&plain[0][..], &plain[1], &plain[2], &plain[3], &dh, &dc, &c, &plain[6]];
        let mut a: [Vec<f32>; 5] = std::array::from_fn(|_| vec![0.0; len]);
        let mut b: [Vec<f32>; 5] = std::array::from_fn(|_| vec![0.0; len]);
        cell_backward(x, a.each_mut().map(|x| x.as_mut_slice()));
        backward_chunk(x, b.each_mut().map(|x| x.as_mut_slice()));
        assert_eq!(a, b);
    }

    #[test]
    fn the_inference_lstm_step_gives_the_training_cells_bits() {
        // Across chunk boundaries (CHUNK cells per task) and batch rows.
        let (b, h, height, width) = (3, 2, 64, 80);
        let values = |len: usize, scale: f32| -> Vec<f32> {
            (0..len).map(|i| ((i * 7919 % 1000) as f32 / 500.0 - 1.0) * scale).collect()
        };
        let g = tensor(values(b * 4 * h * height * width, 4.0), [b, 4 * h, height, width]);
        let c = tensor(values(b * h * height * width, 1.0), [b, h, height, width]);
        let lean = lstm_step(&g, &c);
        let (full, _) = lstm_forward(&g, &c);
        assert_eq!(f32_data(&lean), f32_data(&full));
    }
}

//! Hand-written CPU kernels for the network's hot operations on burn's `flex` backend, each
//! with its own backward pass (a burn backend extension): the 3x3 and 1x1 convolutions, the
//! ConvLSTM state update and the encoder's ReLU + 2x2 max-pooling. Other backends (`cuda`,
//! `wgpu`) keep burn's own operations ([`supported`] decides).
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
        conv_forward(&x, &weight, &bias).0
    }

    fn lstm_cell(gates: FloatTensor<Self>, c: FloatTensor<Self>) -> FloatTensor<Self> {
        lstm_forward(&gates, &c).0
    }

    fn relu_max_pool2(x: FloatTensor<Self>) -> FloatTensor<Self> {
        pool_forward(&x)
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
                for j in 0..si.len() {
                    si[j] = sigmoid(xi[j]);
                    sf[j] = sigmoid(xf[j]);
                    so[j] = sigmoid(xo[j]);
                    tg[j] = tanh(xg[j]);
                    let c_new = sf[j] * cp[j] + si[j] * tg[j];
                    let t = tanh(c_new);
                    cn[j] = c_new;
                    tc[j] = t;
                    h[j] = so[j] * t;
                }
            });
    }
    let state = LstmState {
        activated: tensor(activated, [batch, 4 * hidden, height, width]),
        c: c.to_contiguous(),
        tanh_c: tensor(tanh_c, [batch, hidden, height, width]),
    };
    (tensor(out, [batch, 2 * hidden, height, width]), state)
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
                for j in 0..di.len() {
                    let dc_total = dcn[j] + dh[j] * so[j] * (1.0 - tc[j] * tc[j]);
                    d_o[j] = dh[j] * tc[j] * so[j] * (1.0 - so[j]);
                    di[j] = dc_total * tg[j] * si[j] * (1.0 - si[j]);
                    dgg[j] = dc_total * si[j] * (1.0 - tg[j] * tg[j]);
                    df[j] = dc_total * cb[j] * sf[j] * (1.0 - sf[j]);
                    dc[j] = dc_total * sf[j];
                }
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

/// Writes the 3x3 patch matrix of one image `x` `[c, h, w]` into `patches` `[c * 9, h * w]`
/// (row `c * 9 + ky * 3 + kx` holds the input shifted by `(ky - 1, kx - 1)`, zero outside).
fn im2col3(x: &[f32], c: usize, h: usize, w: usize, patches: &mut [f32]) {
    let n = h * w;
    patches.par_chunks_mut(9 * n).zip(x.par_chunks(n)).take(c).for_each(|(rows, plane)| {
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
    });
}

/// The adjoint of [`im2col3`]: sums a patch-matrix gradient `[c * 9, h * w]` back into the
/// image gradient `[c, h, w]` (overwritten).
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

fn conv_forward(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor) -> (FlexTensor, ConvState) {
    let [batch, cin, height, width] = dims4(x);
    let [cout, wcin, kh, kw] = dims4(weight);
    assert!(wcin == cin && kh == kw && (kh == 1 || kh == 3), "conv_same: 1x1 or 3x3 kernels over {cin} channels");
    let shape = ConvShape { batch, cin, cout, height, width, kernel: kh };
    let (rows, n) = (shape.rows(), shape.pixels());
    let patches = if kh == 1 {
        x.to_contiguous().reshape([batch, rows, n].into())
    } else {
        let x_data = f32_data(x);
        let mut p = vec![0.0f32; batch * rows * n];
        for (xb, pb) in x_data.chunks(cin * n).zip(p.chunks_mut(rows * n)) {
            im2col3(xb, cin, height, width, pb);
        }
        tensor(p, [batch, rows, n])
    };
    let weight = weight.to_contiguous();
    // [1, o, rows] · [b, rows, n] + bias: contiguous operands, so gemm runs at full speed.
    let y = Flex::float_matmul(weight.reshape([1, cout, rows].into()), patches.clone());
    let y = Flex::float_add(y, bias.reshape([1, cout, 1].into()));
    (y.reshape([batch, cout, height, width].into()), ConvState { patches, weight, shape })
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
        for (dpb, dxb) in dp_data.chunks(rows * n).zip(dx.chunks_mut(s.cin * n)) {
            col2im3(dpb, s.cin, s.height, s.width, dxb);
        }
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
}

//! The INFER networks (Srikanth et al., IROS 2019), layer for layer as the official code builds
//! them: a 3-stage convolutional encoder (16, 32, 64 channels, 2x2 max-pools, so 1/8
//! resolution), a ConvLSTM of 64 hidden channels at 1/8, a transposed-convolution decoder
//! (32, 16, 8) and a 1x1 classifier giving one likelihood map (no softmax, no sigmoid).
//!
//! * [`Architecture::Infer`]: skip paths are 1x1 convolutions of the encoder's 1/2 and 1/4
//!   features added after the first two decoder stages (ReLU on both terms).
//! * [`Architecture::InferSkip`]: the skip paths are ConvLSTMs themselves (16 hidden at 1/2,
//!   32 at 1/4). As in the official code, whose ReLU is in place, the skip cells carry
//!   `relu(h)` into the next frame ([`InferNetConfig::official_skip_relu`]).
//! * [`Architecture::EncoderDecoder`]: INFER without the ConvLSTM (1x1 skips, no memory).

use burn::config::Config;
use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::{relu, sigmoid, tanh};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Channels of the encoder's three stages (full, 1/2 and 1/4 resolution before pooling), as
/// the official code builds them: the skips carry stages 1 and 2, the ConvLSTM stage 3, and the
/// decoder comes back through 3 -> 2 -> 1 to [`HEAD_CHANNELS`].
pub const STAGE_CHANNELS: [usize; 3] = [16, 32, 64];

/// Channels of the last decoder stage, which the 1x1 classifier reads.
pub const HEAD_CHANNELS: usize = 8;

/// Which of the paper's networks.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum Architecture {
    /// One ConvLSTM between encoder and decoder, 1x1 convolution skips (`convLSTM` in the code).
    Infer,
    /// ConvLSTMs on the skip paths too (`skipLSTM` in the code): the paper's best model.
    InferSkip,
    /// The encoder-decoder without any LSTM.
    EncoderDecoder,
}

impl Architecture {
    /// Lower-case, dash-separated name (`infer-skip`).
    pub fn name(self) -> &'static str {
        infer_sim::Named::name(self)
    }
}

impl infer_sim::Named for Architecture {
    const ALL: &'static [Self] = &[Architecture::InferSkip, Architecture::Infer, Architecture::EncoderDecoder];

    fn name(self) -> &'static str {
        match self {
            Architecture::Infer => "infer",
            Architecture::InferSkip => "infer-skip",
            Architecture::EncoderDecoder => "encoder-decoder",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Architecture::Infer => "INFER: one ConvLSTM between encoder and decoder, 1x1 convolution skips",
            Architecture::InferSkip => "INFER-Skip: ConvLSTMs on the skip paths too (the paper's best)",
            Architecture::EncoderDecoder => "the encoder-decoder without any LSTM",
        }
    }
}

/// A 3x3 (stride 1, padding 1) or 1x1 convolution with bias. On the `flex` CPU backend it runs
/// the hand-written kernels of [`crate::fused`] (patches built once, backward as three
/// contiguous matrix products: burn's own convolution backward dominated CPU training time);
/// GPU backends keep burn's convolution. Same result (tested).
pub fn conv(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let weight = conv.weight.val();
    match &conv.bias {
        Some(bias) if crate::fused::supported(&weight.device()) => crate::fused::conv_same(x, weight, bias.val()),
        _ => conv.forward(x),
    }
}

/// The decoder's transposed convolution, computed the fastest way for the mode: as matrix
/// products ([`deconv_as_matmul`]) when the weights take gradients (its backward was a quarter
/// of a training step on burn's CPU backend: 35 ms against 14 ms for the 16 -> 8 stage at
/// 64 x 64, batch 4), burn's direct transposed convolution otherwise. Same result (tested).
pub fn deconv(d: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    if d.weight.val().is_require_grad() { deconv_as_matmul(d, x) } else { d.forward(x) }
}

/// The decoder's transposed convolution (kernel 3, stride 2, padding 1, output padding 1) as
/// one matrix product: each of the four output phases `(row, col) mod 2` is a small
/// convolution of the input with 1, 2 or 4 taps of the kernel, so the patches are the input and
/// its three shifts, and the output is the phases interleaved.
///
/// # Shapes
/// - `x`: `[batch, in, height, width]`; output `[batch, out, 2 * height, 2 * width]`
pub fn deconv_as_matmul(d: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let weight = d.weight.val(); // [in, out, 3, 3]
    let [_, o, _, _] = weight.dims();
    let fused = crate::fused::supported(&x.device());
    let patches = if fused {
        crate::fused::deconv_patches(x)
    } else {
        let padded = x.pad([(0, 1), (0, 1)], burn::tensor::ops::PadMode::Constant(0.0));
        let shift = |di: usize, dj: usize| padded.clone().slice([0..b, 0..c, di..di + h, dj..dj + w]);
        Tensor::cat(vec![shift(0, 0), shift(0, 1), shift(1, 0), shift(1, 1)], 1).reshape([b, 4 * c, h * w])
    };
    let tap =
        |ky: usize, kx: usize| weight.clone().slice([0..c, 0..o, ky..ky + 1, kx..kx + 1]).reshape([c, o]).transpose();
    let zero = || Tensor::<2>::zeros([o, c], &weight.device());
    // Rows: output phases (0,0), (0,1), (1,0), (1,1); columns: shifts (0,0), (0,1), (1,0), (1,1).
    let rows = vec![
        Tensor::cat(vec![tap(1, 1), zero(), zero(), zero()], 1),
        Tensor::cat(vec![tap(1, 2), tap(1, 0), zero(), zero()], 1),
        Tensor::cat(vec![tap(2, 1), zero(), tap(0, 1), zero()], 1),
        Tensor::cat(vec![tap(2, 2), tap(2, 0), tap(0, 2), tap(0, 0)], 1),
    ];
    let matrix = Tensor::cat(rows, 0).reshape([1, 4 * o, 4 * c]);
    let phases = matrix.matmul(patches);
    let y = if fused {
        crate::fused::interleave_phases(phases, h, w)
    } else {
        phases.reshape([b, 2, 2, o, h, w]).permute([0, 3, 4, 1, 5, 2]).reshape([b, o, 2 * h, 2 * w])
    };
    match &d.bias {
        Some(bias) => y + bias.val().reshape([1, o, 1, 1]),
        None => y,
    }
}

/// Nearest-neighbour doubling: cell `(i, j)` becomes cells `2i..2i + 2, 2j..2j + 2`.
///
/// # Shapes
/// - `x`: `[batch, channels, height, width]`; output `[batch, channels, 2 * height, 2 * width]`
pub fn nearest_double(x: Tensor<4>) -> Tensor<4> {
    if crate::fused::supported(&x.device()) {
        return crate::fused::nearest_double(x);
    }
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h, 1, w, 1]).expand([b, c, h, 2, w, 2]).reshape([b, c, 2 * h, 2 * w])
}

/// One decoder stage's upsampling: the transposed convolution, or doubling then a convolution.
fn up(transposed: &Option<ConvTranspose2d>, resize: &Option<Conv2d>, x: Tensor<4>) -> Tensor<4> {
    match (transposed, resize) {
        (Some(d), _) => deconv(d, x),
        (None, Some(c)) => conv(c, nearest_double(x)),
        (None, None) => unreachable!("InferNetConfig::init builds one upsampling per stage"),
    }
}

/// A convolutional LSTM cell: one 3x3 convolution over `concat(x, h)` gives the gates
/// `i, f, o, g` (in that order, as PyTorch's official cell); `c' = σ(f)·c + σ(i)·tanh(g)`,
/// `h' = σ(o)·tanh(c')`. On the `flex` backend the state update is one fused kernel with its
/// own backward ([`crate::fused::lstm_cell`]) instead of a dozen element-wise tensor passes.
#[derive(Module, Debug)]
pub struct ConvLstm {
    /// The gate convolution, `[4 * hidden, input + hidden, 3, 3]`.
    pub conv: Conv2d,
    /// Hidden channels.
    pub hidden: usize,
}

/// Hidden and cell state of one ConvLSTM, each `[batch, hidden, height, width]`.
#[derive(Clone, Debug)]
pub struct LstmState {
    /// Hidden state.
    pub h: Tensor<4>,
    /// Cell state.
    pub c: Tensor<4>,
}

impl LstmState {
    /// Zero state.
    pub fn zeros(batch: usize, hidden: usize, height: usize, width: usize, device: &Device) -> Self {
        let z = Tensor::zeros([batch, hidden, height, width], device);
        Self { h: z.clone(), c: z }
    }

    /// The state with its graph history cut (truncated backpropagation through time).
    pub fn detached(&self) -> Self {
        Self { h: self.h.clone().detach(), c: self.c.clone().detach() }
    }

    /// Keeps batch rows where `keep` is 1 and zeroes the others (`keep`: `[batch, 1, 1, 1]`).
    pub fn masked(&self, keep: &Tensor<4>) -> Self {
        Self { h: self.h.clone() * keep.clone(), c: self.c.clone() * keep.clone() }
    }
}

impl ConvLstm {
    /// One step.
    ///
    /// # Shapes
    /// - `x`: `[batch, input, height, width]`
    /// - state and output: `[batch, hidden, height, width]`
    pub fn forward(&self, x: Tensor<4>, state: &LstmState) -> LstmState {
        let gates = conv(&self.conv, Tensor::cat(vec![x, state.h.clone()], 1));
        if crate::fused::supported(&gates.device()) {
            let (h, c) = crate::fused::lstm_cell(gates, state.c.clone());
            return LstmState { h, c };
        }
        let mut g = gates.chunk(4, 1).into_iter();
        let (i, f, o, g) = (g.next().unwrap(), g.next().unwrap(), g.next().unwrap(), g.next().unwrap());
        let c = sigmoid(f) * state.c.clone() + sigmoid(i) * tanh(g);
        let h = sigmoid(o) * tanh(c.clone());
        LstmState { h, c }
    }
}

/// A skip path: a 1x1 convolution or a ConvLSTM.
#[derive(Module, Debug)]
pub enum Skip {
    /// 1x1 convolution (INFER, encoder-decoder).
    Conv(Conv2d),
    /// ConvLSTM (INFER-Skip).
    Lstm(ConvLstm),
}

/// How each decoder stage doubles the resolution.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum Upsampling {
    /// The official transposed convolution (kernel 3, stride 2, padding 1, output padding 1).
    /// It centres input cell `i` on output cell `2i` while the encoder's 2x2 pooling put the
    /// content of cells `2i, 2i + 1` into it: every stage moves the map by half an output cell
    /// (3.5 input cells for the bottleneck's path) until the kernels learn to be asymmetric.
    Transposed,
    /// Nearest-neighbour doubling then a 3x3 convolution (a resize-convolution): cell `i`
    /// becomes cells `2i, 2i + 1`, so every path stays aligned with the input grid and with a
    /// prior residual added at the output.
    NearestConv,
}

impl infer_sim::Named for Upsampling {
    const ALL: &'static [Self] = &[Upsampling::Transposed, Upsampling::NearestConv];

    fn name(self) -> &'static str {
        match self {
            Upsampling::Transposed => "transposed",
            Upsampling::NearestConv => "nearest-conv",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Upsampling::Transposed => {
                "transposed convolutions, as the official code (each stage shifts the map by half a cell)"
            }
            Upsampling::NearestConv => {
                "nearest-neighbour doubling then a 3x3 convolution (stays aligned with the input grid)"
            }
        }
    }
}

/// Configuration of an INFER network; saved beside every checkpoint.
#[derive(Config, Debug, PartialEq)]
pub struct InferNetConfig {
    /// Which network.
    pub architecture: Architecture,
    /// Input channels (5 for the full grid; fewer for channel ablations).
    #[config(default = 5)]
    pub in_channels: usize,
    /// Carry `relu(h)` of the skip ConvLSTMs into the next frame, as the official INFER-Skip
    /// does through its in-place ReLU (needed to reproduce official checkpoints).
    #[config(default = true)]
    pub official_skip_relu: bool,
    /// Start the 1x1 classifier at zero instead of the official init (whose standard deviation
    /// of sqrt(2) puts noise of order 1 on every cell): the first maps are then flat, or the
    /// prior residual alone ([`crate::prior`]). None: the official init.
    pub zero_classifier: Option<bool>,
    /// How the decoder upsamples (None: [`Upsampling::Transposed`], the official).
    pub upsampling: Option<Upsampling>,
    /// Beyond the paper: an [`OffsetHead`] regressing each step's position as an offset from
    /// the constant-velocity extrapolation, in the target's frame (None: no head; the position
    /// is decoded from the map).
    pub offset_head: Option<bool>,
}

impl InferNetConfig {
    /// The decoder's upsampling.
    pub fn upsampling_kind(&self) -> Upsampling {
        self.upsampling.unwrap_or(Upsampling::Transposed)
    }

    /// Whether the network has an [`OffsetHead`].
    pub fn has_offset_head(&self) -> bool {
        self.offset_head == Some(true)
    }
}

/// Inputs of the [`OffsetHead`]: the map's expected position relative to the anchor, in the
/// target's frame (2), the target's observed motion and the step's horizon
/// ([`crate::prior::Motion`]), and the last decoder features pooled under the map's softmax and
/// under the anchor's Gaussian ([`HEAD_CHANNELS`] each).
pub const OFFSET_INPUTS: usize = 2 + MOTION_INPUTS + 2 * HEAD_CHANNELS;

/// Inputs of the [`OffsetHead`] that describe the target's motion and the step's horizon
/// ([`crate::prior::Motion::scaled`]).
pub const MOTION_INPUTS: usize = 4;

/// Hidden units of the [`OffsetHead`].
const OFFSET_HIDDEN: usize = 32;

/// Beyond the paper: a small regression head beside the heatmap. From [`OFFSET_INPUTS`] it
/// gives the step's position as an offset `(forward, left)` in metres from an anchor (the
/// constant-velocity extrapolation, [`crate::prior`]), in the frame of the target's heading.
/// Its output layer starts at zero, so the untrained head *is* constant velocity, and unlike a
/// zero classifier on a symmetric blob (whose expected position has almost no gradient) its
/// first update already moves the position: sub-cell precision without a finer grid.
#[derive(Module, Debug)]
pub struct OffsetHead {
    hidden: Linear,
    out: Linear,
}

impl OffsetHead {
    /// The offsets `[batch, 2]` of inputs `z` (`[batch, OFFSET_INPUTS]`).
    pub fn forward(&self, z: Tensor<2>) -> Tensor<2> {
        self.out.forward(relu(self.hidden.forward(z)))
    }
}

/// An INFER network.
#[derive(Module, Debug)]
pub struct InferNet {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    pool: MaxPool2d,
    lstm: Option<ConvLstm>,
    skip1: Skip,
    skip2: Skip,
    // One of each pair is present, by [`Upsampling`]; separate optional fields (not an enum)
    // keep the official layout's weight names (`deconv3.weight`) in older checkpoints.
    deconv3: Option<ConvTranspose2d>,
    deconv2: Option<ConvTranspose2d>,
    deconv1: Option<ConvTranspose2d>,
    resize3: Option<Conv2d>,
    resize2: Option<Conv2d>,
    resize1: Option<Conv2d>,
    classifier: Conv2d,
    skip_relu: bool,
    offset: Option<OffsetHead>,
}

/// Recurrent state of an [`InferNet`] (empty parts for the parts a network does not have).
#[derive(Clone, Debug)]
pub struct NetState {
    /// The 1/8-resolution ConvLSTM.
    pub mid: Option<LstmState>,
    /// The 1/2-resolution skip ConvLSTM (INFER-Skip).
    pub skip1: Option<LstmState>,
    /// The 1/4-resolution skip ConvLSTM (INFER-Skip).
    pub skip2: Option<LstmState>,
}

impl NetState {
    fn map(&self, f: impl Fn(&LstmState) -> LstmState) -> Self {
        Self { mid: self.mid.as_ref().map(&f), skip1: self.skip1.as_ref().map(&f), skip2: self.skip2.as_ref().map(&f) }
    }

    /// The state with its graph history cut.
    pub fn detached(&self) -> Self {
        self.map(LstmState::detached)
    }

    /// Zeroes batch rows where `keep` is 0 (`[batch]` of 0/1).
    pub fn masked(&self, keep: &Tensor<1>) -> Self {
        let [b] = keep.dims();
        let k = keep.clone().reshape([b, 1, 1, 1]);
        self.map(|s| s.masked(&k))
    }
}

/// Draws the official initialisation: weights normal with standard deviation
/// `sqrt(2 / (kh * kw * out_channels))`, biases zero. Host-side and seeded, so the same seed
/// gives the same weights on every backend.
struct Init<'a> {
    rng: ChaCha8Rng,
    device: &'a Device,
}

impl Init<'_> {
    /// `n` draws of a zero-mean normal of standard deviation `std`.
    fn gaussian(&mut self, n: usize, std: f64) -> Vec<f32> {
        (0..n)
            .map(|_| {
                // Box-Muller: exact and independent of any backend's generator.
                let u1: f64 = self.rng.random::<f64>().max(f64::MIN_POSITIVE);
                let u2: f64 = self.rng.random();
                (std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
            })
            .collect()
    }

    fn normal(&mut self, shape: [usize; 4], out_channels: usize) -> Param<Tensor<4>> {
        let std = (2.0 / (shape[2] * shape[3] * out_channels) as f64).sqrt();
        let values = self.gaussian(shape.iter().product::<usize>(), std);
        Param::from_tensor(Tensor::from_data(TensorData::new(values, shape), self.device))
    }

    fn zeros(&self, n: usize) -> Option<Param<Tensor<1>>> {
        Some(Param::from_tensor(Tensor::zeros([n], self.device)))
    }

    fn conv(&mut self, cin: usize, cout: usize, k: usize) -> Conv2d {
        let pad = k / 2;
        let mut c = Conv2dConfig::new([cin, cout], [k, k])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .init(self.device);
        c.weight = self.normal([cout, cin, k, k], cout);
        c.bias = self.zeros(cout);
        c
    }

    /// Kernel 3, stride 2, padding 1, output padding 1: doubles the resolution.
    fn deconv(&mut self, cin: usize, cout: usize) -> ConvTranspose2d {
        let mut d = ConvTranspose2dConfig::new([cin, cout], [3, 3])
            .with_stride([2, 2])
            .with_padding([1, 1])
            .with_padding_out([1, 1])
            .init(self.device);
        d.weight = self.normal([cin, cout, 3, 3], cout);
        d.bias = self.zeros(cout);
        d
    }

    /// He-normal weights (`sqrt(2 / inputs)`), zero bias; all zero with `zero`.
    fn linear(&mut self, inputs: usize, outputs: usize, zero: bool) -> Linear {
        let mut l = LinearConfig::new(inputs, outputs).init(self.device);
        let values = if zero {
            vec![0.0; inputs * outputs]
        } else {
            self.gaussian(inputs * outputs, (2.0 / inputs as f64).sqrt())
        };
        l.weight = Param::from_tensor(Tensor::from_data(TensorData::new(values, [inputs, outputs]), self.device));
        l.bias = self.zeros(outputs);
        l
    }

    fn lstm(&mut self, input: usize, hidden: usize) -> ConvLstm {
        ConvLstm { conv: self.conv(input + hidden, 4 * hidden, 3), hidden }
    }
}

impl InferNetConfig {
    /// A network with the official initialisation drawn from `seed` (see [`Init`]).
    pub fn init(&self, seed: u64, device: &Device) -> InferNet {
        let mut init = Init { rng: ChaCha8Rng::seed_from_u64(seed), device };
        let lstm_skips = self.architecture == Architecture::InferSkip;
        let ([c1, c2, c3], head) = (STAGE_CHANNELS, HEAD_CHANNELS);
        let conv1 = init.conv(self.in_channels, c1, 3);
        let conv2 = init.conv(c1, c2, 3);
        let conv3 = init.conv(c2, c3, 3);
        let lstm = (self.architecture != Architecture::EncoderDecoder).then(|| init.lstm(c3, c3));
        let mut skip = |c: usize| if lstm_skips { Skip::Lstm(init.lstm(c, c)) } else { Skip::Conv(init.conv(c, c, 1)) };
        let (skip1, skip2) = (skip(c1), skip(c2));
        let transposed = self.upsampling_kind() == Upsampling::Transposed;
        let net = InferNet {
            conv1,
            conv2,
            conv3,
            pool: MaxPool2dConfig::new([2, 2]).init(),
            lstm,
            skip1,
            skip2,
            deconv3: transposed.then(|| init.deconv(c3, c2)),
            deconv2: transposed.then(|| init.deconv(c2, c1)),
            deconv1: transposed.then(|| init.deconv(c1, head)),
            resize3: (!transposed).then(|| init.conv(c3, c2, 3)),
            resize2: (!transposed).then(|| init.conv(c2, c1, 3)),
            resize1: (!transposed).then(|| init.conv(c1, head, 3)),
            classifier: {
                let mut c = init.conv(head, 1, 1);
                if self.zero_classifier == Some(true) {
                    c.weight = Param::from_tensor(Tensor::zeros([1, head, 1, 1], device));
                }
                c
            },
            skip_relu: self.official_skip_relu,
            // Drawn last, so a network's other weights do not depend on whether it has one.
            offset: self.has_offset_head().then(|| OffsetHead {
                hidden: init.linear(OFFSET_INPUTS, OFFSET_HIDDEN, false),
                out: init.linear(OFFSET_HIDDEN, 2, true),
            }),
        };
        net.map(&mut SequentialIds(0))
    }
}

/// Numbers the parameters in module order. burn draws parameter ids at random and checkpoints
/// store them (the optimiser state is keyed by them), so without this two runs of the same
/// seed would train the same weights but write different bytes.
struct SequentialIds(u64);

impl ModuleMapper for SequentialIds {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (_, tensor, mapper) = param.consume();
        self.0 += 1;
        Param::from_mapped_value(ParamId::from(self.0), tensor, mapper)
    }
}

impl InferNet {
    /// The zero state for a batch at input size `height x width` (divisible by 8).
    pub fn zero_state(&self, batch: usize, height: usize, width: usize, device: &Device) -> NetState {
        let [c1, c2, c3] = STAGE_CHANNELS;
        let lstm = |s: &Skip, c: usize, r: usize| match s {
            Skip::Lstm(_) => Some(LstmState::zeros(batch, c, height / r, width / r, device)),
            Skip::Conv(_) => None,
        };
        NetState {
            mid: self.lstm.as_ref().map(|_| LstmState::zeros(batch, c3, height / 8, width / 8, device)),
            skip1: lstm(&self.skip1, c1, 2),
            skip2: lstm(&self.skip2, c2, 4),
        }
    }

    /// One frame: the likelihood map and the next state.
    ///
    /// # Shapes
    /// - `x`: `[batch, in_channels, height, width]`, height and width divisible by 8
    /// - output: `[batch, 1, height, width]`
    pub fn forward(&self, x: Tensor<4>, state: &NetState) -> (Tensor<4>, NetState) {
        let (map, _, next) = self.forward_features(x, state);
        (map, next)
    }

    /// [`InferNet::forward`], also returning the last decoder stage's features, the
    /// classifier's input (`[batch, HEAD_CHANNELS, height, width]`).
    pub fn forward_features(&self, x: Tensor<4>, state: &NetState) -> (Tensor<4>, Tensor<4>, NetState) {
        let a1 = self.relu_pool(conv(&self.conv1, x));
        let a2 = self.relu_pool(conv(&self.conv2, a1.clone()));
        let a3 = self.relu_pool(conv(&self.conv3, a2.clone()));
        let (mid, mid_state) = match (&self.lstm, &state.mid) {
            (Some(cell), Some(s)) => {
                let s = cell.forward(a3, s);
                (s.h.clone(), Some(s))
            }
            _ => (a3, None),
        };
        let (s2, skip2_state) = self.skip(&self.skip2, a2, state.skip2.as_ref());
        let (s1, skip1_state) = self.skip(&self.skip1, a1, state.skip1.as_ref());
        let d = relu(up(&self.deconv3, &self.resize3, mid)) + s2;
        let d = relu(up(&self.deconv2, &self.resize2, d)) + s1;
        let d = relu(up(&self.deconv1, &self.resize1, d));
        let map = conv(&self.classifier, d.clone());
        (map, d, NetState { mid: mid_state, skip1: skip1_state, skip2: skip2_state })
    }

    /// The [`OffsetHead`], if the network has one.
    pub fn offset_head(&self) -> Option<&OffsetHead> {
        self.offset.as_ref()
    }

    /// `pool(relu(x))`: one fused pass on the `flex` backend.
    fn relu_pool(&self, x: Tensor<4>) -> Tensor<4> {
        if crate::fused::supported(&x.device()) { crate::fused::relu_max_pool2(x) } else { self.pool.forward(relu(x)) }
    }

    /// A skip path's contribution `relu(skip(x))` and its next state.
    fn skip(&self, skip: &Skip, x: Tensor<4>, state: Option<&LstmState>) -> (Tensor<4>, Option<LstmState>) {
        match (skip, state) {
            (Skip::Conv(c), _) => (relu(conv(c, x)), None),
            (Skip::Lstm(cell), Some(s)) => {
                let next = cell.forward(x, s);
                let out = relu(next.h.clone());
                let carried = if self.skip_relu { LstmState { h: out.clone(), c: next.c } } else { next };
                (out, Some(carried))
            }
            (Skip::Lstm(_), None) => panic!("an LSTM skip needs its state: build it with zero_state"),
        }
    }

    /// The network with its encoder (the three input convolutions) frozen: fine-tuning then
    /// updates only the recurrent cells, the skips and the decoder.
    pub fn with_frozen_encoder(mut self) -> Self {
        self.conv1 = self.conv1.no_grad();
        self.conv2 = self.conv2.no_grad();
        self.conv3 = self.conv3.no_grad();
        self
    }

    /// Mutable access to every layer, for weight import.
    pub(crate) fn parts_mut(&mut self) -> Parts<'_> {
        Parts {
            conv1: &mut self.conv1,
            conv2: &mut self.conv2,
            conv3: &mut self.conv3,
            lstm: self.lstm.as_mut(),
            skip1: &mut self.skip1,
            skip2: &mut self.skip2,
            deconv3: self.deconv3.as_mut(),
            deconv2: self.deconv2.as_mut(),
            deconv1: self.deconv1.as_mut(),
            classifier: &mut self.classifier,
        }
    }
}

/// Borrowed layers of an [`InferNet`].
pub(crate) struct Parts<'a> {
    pub conv1: &'a mut Conv2d,
    pub conv2: &'a mut Conv2d,
    pub conv3: &'a mut Conv2d,
    pub lstm: Option<&'a mut ConvLstm>,
    pub skip1: &'a mut Skip,
    pub skip2: &'a mut Skip,
    /// None with [`Upsampling::NearestConv`] (no official layout).
    pub deconv3: Option<&'a mut ConvTranspose2d>,
    pub deconv2: Option<&'a mut ConvTranspose2d>,
    pub deconv1: Option<&'a mut ConvTranspose2d>,
    pub classifier: &'a mut Conv2d,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matmul_transposed_convolution_equals_burns() {
        let device = Device::flex();
        let mut init = Init { rng: ChaCha8Rng::seed_from_u64(4), device: &device };
        for (cin, cout) in [(64, 32), (16, 8)] {
            let mut d = init.deconv(cin, cout);
            d.bias =
                Some(Param::from_tensor(Tensor::<1>::random([cout], burn::tensor::Distribution::Default, &device)));
            let x = Tensor::<4>::random([2, cin, 6, 5], burn::tensor::Distribution::Default, &device);
            let diff: f32 = (deconv_as_matmul(&d, x.clone()) - d.forward(x)).abs().max().into_scalar();
            assert!(diff < 1e-4, "{cin}->{cout}: {diff}");
        }
    }

    /// (row, col) centroid, in cell indices, of a one-channel map.
    fn centroid(y: Tensor<4>) -> (f64, f64) {
        let [_, _, _, cols] = y.dims();
        let v = y.into_data().try_to_vec::<f32>().unwrap();
        let (mut sum, mut row, mut col) = (0.0, 0.0, 0.0);
        for (i, w) in v.iter().enumerate() {
            sum += *w as f64;
            row += *w as f64 * (i / cols) as f64;
            col += *w as f64 * (i % cols) as f64;
        }
        (row / sum, col / sum)
    }

    #[test]
    fn the_official_transposed_convolution_shifts_maps_by_half_an_output_cell() {
        // A symmetric kernel (all taps 1) and one lit input cell: the response is centred on
        // output cell 2i, while input cell i covers output cells 2i and 2i + 1 (centre 2i + 0.5
        // in cell indices). Why a prior added at the output and the network's own maps
        // disagree until the kernels learn to be asymmetric (see the cv-prior model card).
        let device = Device::flex();
        let mut init = Init { rng: ChaCha8Rng::seed_from_u64(0), device: &device };
        let mut d = init.deconv(1, 1);
        d.weight = Param::from_tensor(Tensor::ones([1, 1, 3, 3], &device));
        d.bias = Some(Param::from_tensor(Tensor::zeros([1], &device)));
        let mut x = vec![0.0f32; 64];
        x[4 * 8 + 4] = 1.0;
        let y = d.forward(Tensor::<4>::from_data(TensorData::new(x, [1, 1, 8, 8]), &device));
        assert_eq!(centroid(y), (8.0, 8.0), "centred on output cell 2i = 8, not 8.5");
    }

    #[test]
    fn nearest_conv_upsampling_keeps_a_lit_cell_where_it_was() {
        // The same lit cell through doubling and a symmetric 3x3 kernel: centred on 2i + 0.5,
        // the centre of the two output cells input cell i covers.
        let device = Device::flex();
        let mut init = Init { rng: ChaCha8Rng::seed_from_u64(0), device: &device };
        let mut c = init.conv(1, 1, 3);
        c.weight = Param::from_tensor(Tensor::ones([1, 1, 3, 3], &device));
        let mut x = vec![0.0f32; 64];
        x[4 * 8 + 4] = 1.0;
        let y = conv(&c, nearest_double(Tensor::<4>::from_data(TensorData::new(x, [1, 1, 8, 8]), &device)));
        assert_eq!(centroid(y), (8.5, 8.5));
    }

    #[test]
    fn both_decoders_give_full_resolution_maps_and_only_the_official_one_imports() {
        let device = Device::flex();
        for up in [Upsampling::Transposed, Upsampling::NearestConv] {
            let net = InferNetConfig::new(Architecture::InferSkip).with_upsampling(Some(up)).init(1, &device);
            let x = Tensor::<4>::random([2, 5, 16, 24], burn::tensor::Distribution::Default, &device);
            let (y, _) = net.forward(x, &net.zero_state(2, 16, 24, &device));
            assert_eq!(y.dims(), [2, 1, 16, 24], "{up:?}");
            let mut net = net;
            assert_eq!(net.parts_mut().deconv1.is_some(), up == Upsampling::Transposed);
        }
    }

    #[test]
    fn inference_modules_take_the_direct_transposed_convolution() {
        let plain = InferNetConfig::new(Architecture::InferSkip).init(0, &Device::flex());
        assert!(!plain.valid().conv1.weight.val().is_require_grad());
        let trained = InferNetConfig::new(Architecture::InferSkip).init(0, &Device::flex().autodiff());
        assert!(trained.conv1.weight.val().is_require_grad());
        assert!(!trained.valid().conv1.weight.val().is_require_grad());
    }
}

//! Speed of the INFER-Skip network, measured the way `../shared/bench/infer_skip_torch.py`
//! measures its PyTorch peer: random inputs, a `seq`-frame truncated-BPTT window, forward +
//! backward + global gradient clipping + Adam step for training, forward only for inference;
//! and the roofline beside it: the step's arithmetic counted layer by layer
//! ([`layer_products`]) and the rate a plain f32 GEMM of the same shapes reaches
//! ([`gemm_rate`]), so "close to the machine's limit" is a number.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};

use crate::network::{Architecture, HEAD_CHANNELS, InferNetConfig, STAGE_CHANNELS, Upsampling};
use crate::training::clip_global_norm;

/// Wall milliseconds per (frame, sample) of each of `iters` iterations.
pub fn infer_skip(size: usize, batch: usize, seq: usize, iters: usize, train: bool, device: &Device) -> Vec<f64> {
    let device = if train { device.clone().autodiff() } else { device.clone() };
    let mut net = InferNetConfig::new(Architecture::InferSkip).init(0, &device);
    if !train {
        net = net.valid();
    }
    let mut optim = AdamConfig::new().init();
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let start = Instant::now();
        let mut state = net.zero_state(batch, size, size, &device);
        let mut loss: Option<Tensor<1>> = None;
        for _ in 0..seq {
            let x = Tensor::<4>::random([batch, 5, size, size], Distribution::Default, &device);
            let (out, next) = net.forward(x, &state);
            state = next;
            if train {
                let y = Tensor::<4>::random([batch, 1, size, size], Distribution::Default, &device);
                let l = (out - y).powf_scalar(2.0).mean();
                loss = Some(match loss {
                    Some(a) => a + l,
                    None => l,
                });
            } else {
                // Force the computation, as PyTorch's eager mode does.
                let _ = out.into_data();
            }
        }
        if let Some(loss) = loss {
            let mut grads = GradientsParams::from_grads(loss.backward(), &net);
            clip_global_norm(&net, &mut grads, 10.0);
            net = optim.step(1e-4, net, grads);
        }
        // Wait for the last results (lazy backends).
        let _ = net.clone().into_record();
        times.push(start.elapsed().as_secs_f64() * 1e3 / (seq * batch) as f64);
    }
    times
}

/// Median of all iterations but the first (warm-up), as the peer reports.
pub fn median_after_warmup(times: &[f64]) -> f64 {
    let mut v: Vec<f64> = if times.len() > 1 { times[1..].to_vec() } else { times.to_vec() };
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
}

/// One convolution of the network as the matrix product it amounts to, per sample: output
/// channels by input channels times taps, over `cells` output cells (input cells for a
/// transposed convolution, whose product is `[out * taps, in] x [in, cells]`).
#[derive(Clone, Debug, PartialEq)]
pub struct LayerProduct {
    /// The layer (`conv1`, `lstm`, `skip1`, `up3`, `classifier`, ...).
    pub name: &'static str,
    /// Input channels (input plus hidden for a ConvLSTM's gate convolution).
    pub inputs: usize,
    /// Output channels (four gates times hidden for a ConvLSTM).
    pub outputs: usize,
    /// Kernel taps (9 for 3x3, 1 for 1x1).
    pub taps: usize,
    /// Cells the product runs over, per sample.
    pub cells: usize,
    /// Whether the backward pass needs the gradient of the layer's input (not for the first
    /// layer, whose input is data).
    pub input_grad: bool,
    /// Transposed convolution (the product's shape differs; its arithmetic does not).
    pub transposed: bool,
}

impl LayerProduct {
    /// `(m, k, n)` of the product for a batch of `batch`: `[m, k] x [k, n]`.
    pub fn shape(&self, batch: usize) -> (usize, usize, usize) {
        if self.transposed {
            (self.outputs * self.taps, self.inputs, self.cells * batch)
        } else {
            (self.outputs, self.inputs * self.taps, self.cells * batch)
        }
    }

    /// Floating-point operations of the forward product (a multiply-add counts two) per sample.
    pub fn forward_flops(&self) -> f64 {
        2.0 * (self.outputs * self.inputs * self.taps * self.cells) as f64
    }

    /// Forward plus backward per sample: the weight gradient and, where needed, the input
    /// gradient are products of the same size as the forward.
    pub fn training_flops(&self) -> f64 {
        self.forward_flops() * if self.input_grad { 3.0 } else { 2.0 }
    }
}

/// The convolutions of one frame of `config`'s network at `size x size` (a multiple of 8), in
/// the order [`crate::InferNet::forward`] runs them. Element-wise work (activations, the
/// LSTM state update, pooling, the optimiser) is left out: it is a few percent of the
/// arithmetic, and not GEMM-bound.
pub fn layer_products(config: &InferNetConfig, size: usize) -> Vec<LayerProduct> {
    let cells = |r: usize| (size / r) * (size / r);
    let layer = |name, inputs, outputs, taps, r| LayerProduct {
        name,
        inputs,
        outputs,
        taps,
        cells: cells(r),
        input_grad: true,
        transposed: false,
    };
    let ([c1, c2, c3], head) = (STAGE_CHANNELS, HEAD_CHANNELS);
    let mut v = vec![
        LayerProduct { input_grad: false, ..layer("conv1", config.in_channels, c1, 9, 1) },
        layer("conv2", c1, c2, 9, 2),
        layer("conv3", c2, c3, 9, 4),
    ];
    if config.architecture != Architecture::EncoderDecoder {
        v.push(layer("lstm", 2 * c3, 4 * c3, 9, 8));
    }
    if config.architecture == Architecture::InferSkip {
        v.push(layer("skip2", 2 * c2, 4 * c2, 9, 4));
        v.push(layer("skip1", 2 * c1, 4 * c1, 9, 2));
    } else {
        v.push(layer("skip2", c2, c2, 1, 4));
        v.push(layer("skip1", c1, c1, 1, 2));
    }
    for (name, inputs, outputs, r) in [("up3", c3, c2, 8), ("up2", c2, c1, 4), ("up1", c1, head, 2)] {
        v.push(match config.upsampling_kind() {
            Upsampling::Transposed => LayerProduct { transposed: true, ..layer(name, inputs, outputs, 9, r) },
            // Doubling first: the 3x3 convolution runs at the finer resolution.
            Upsampling::NearestConv => layer(name, inputs, outputs, 9, r / 2),
        });
    }
    v.push(layer("classifier", head, 1, 1, 1));
    v
}

/// Floating-point operations per frame-sample of a training step (`train`) or a forward pass.
pub fn frame_flops(layers: &[LayerProduct], train: bool) -> f64 {
    layers.iter().map(|l| if train { l.training_flops() } else { l.forward_flops() }).sum()
}

/// GFLOP/s a plain f32 GEMM reaches on `layers`' product shapes at `batch`, on `threads`
/// threads (1: the calling thread alone): the arithmetic of one forward of every layer over
/// the sum of each product's best of `reps` timed runs (after one warm-up). The training
/// step's backward products have the same sizes, transposed.
pub fn gemm_rate(layers: &[LayerProduct], batch: usize, threads: usize, reps: usize) -> f64 {
    let (mut flops, mut seconds) = (0.0, 0.0);
    for l in layers {
        let (m, k, n) = l.shape(batch);
        // Values of order 1 that never go subnormal.
        let fill = |len: usize| (0..len).map(|i| 0.5 + (i % 7) as f32 * 0.01).collect::<Vec<f32>>();
        let (lhs, rhs, mut dst) = (fill(m * k), fill(k * n), vec![0f32; m * n]);
        let best = (0..=reps.max(1))
            .map(|_| {
                let t = Instant::now();
                crate::fused::gemm_row_major(m, k, n, &lhs, &rhs, &mut dst, threads);
                t.elapsed().as_secs_f64()
            })
            .skip(1)
            .fold(f64::INFINITY, f64::min);
        flops += l.forward_flops() * batch as f64;
        seconds += best;
    }
    flops / seconds / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counted_products_hold_every_weight_of_each_network() {
        let device = burn::tensor::Device::flex();
        for architecture in [Architecture::InferSkip, Architecture::Infer, Architecture::EncoderDecoder] {
            for upsampling in [Upsampling::Transposed, Upsampling::NearestConv] {
                let config = InferNetConfig::new(architecture).with_upsampling(Some(upsampling));
                let net = config.init(0, &device);
                // Each layer's weights are its product's left matrix; one bias per output channel.
                let counted: usize =
                    layer_products(&config, 64).iter().map(|l| l.outputs * l.inputs * l.taps + l.outputs).sum();
                assert_eq!(counted, net.num_params(), "{architecture:?} {upsampling:?}");
            }
        }
    }

    #[test]
    fn the_arithmetic_scales_with_the_cells_and_the_backward_doubles_it_but_for_the_data() {
        let config = InferNetConfig::new(Architecture::InferSkip);
        let (small, large) = (layer_products(&config, 64), layer_products(&config, 128));
        assert_eq!(frame_flops(&large, false), 4.0 * frame_flops(&small, false));
        // conv1 at 64 x 64: 16 outputs x (5 x 9) x 4096 cells x 2, and no input gradient.
        assert_eq!(small[0].forward_flops(), 2.0 * 16.0 * 45.0 * 4096.0);
        let conv1 = small[0].forward_flops();
        assert_eq!(frame_flops(&small, true), 3.0 * frame_flops(&small, false) - conv1);
        // The transposed convolution's product is [out x taps, in] x [in, input cells].
        let up3 = small.iter().find(|l| l.name == "up3").unwrap();
        assert_eq!(up3.shape(4), (32 * 9, 64, 64 * 4));
    }

    #[test]
    fn the_gemm_computes_the_product_it_times() {
        let (lhs, rhs) = (vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], vec![1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        let mut dst = vec![0.0; 4];
        crate::fused::gemm_row_major(2, 3, 2, &lhs, &rhs, &mut dst, 1);
        assert_eq!(dst, vec![4.0, 5.0, 10.0, 11.0]);
        let layers = layer_products(&InferNetConfig::new(Architecture::InferSkip), 16);
        assert!(gemm_rate(&layers, 1, 1, 1) > 0.0);
    }
}

//! Speed of the INFER-Skip network, measured the way `../shared/bench/infer_skip_torch.py`
//! measures its PyTorch peer: random inputs, a `seq`-frame truncated-BPTT window, forward +
//! backward + global gradient clipping + Adam step for training, forward only for inference.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};

use crate::network::{Architecture, InferNetConfig};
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

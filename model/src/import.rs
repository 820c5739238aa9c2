//! Loading weights saved under the official PyTorch parameter names (`conv1.weight`,
//! `convlstm.conv.weight`, `skip1.conv.weight` or `skip1.weight`, `deconv3.weight`,
//! `classifier.weight`, ...) from a safetensors file.
//!
//! Layouts match burn's: Conv2d `[out, in, kh, kw]`, ConvTranspose2d `[in, out, kh, kw]`, and
//! the ConvLSTM gate convolution over `concat(x, h)` with outputs in the order `i, f, o, g`.

use std::path::Path;

use burn::module::Param;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::tensor::{Device, Tensor, TensorData};
use safetensors::SafeTensors;

use crate::error::{ModelError, Result};
use crate::network::{Architecture, InferNet, InferNetConfig, Skip};

/// Order of the input channels the imported network expects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputOrder {
    /// The official code's order: target, lane, obstacles, road, vehicles.
    Official,
    /// This project's grid order: target, vehicles, road, lane, obstacles (`infer_sim::Channel`).
    Grid,
}

/// Position in the official order of each channel of the grid order.
pub const GRID_FROM_OFFICIAL: [usize; 5] = [0, 4, 3, 1, 2];

/// A safetensors file opened for reading named tensors with clear errors.
pub struct TensorFile<'a> {
    path: &'a Path,
    tensors: SafeTensors<'a>,
}

impl<'a> TensorFile<'a> {
    /// Parses `bytes` read from `path`.
    pub fn parse(path: &'a Path, bytes: &'a [u8]) -> Result<Self> {
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| ModelError::Corrupt {
            path: path.into(),
            format: "safetensors",
            message: e.to_string(),
        })?;
        Ok(Self { path, tensors })
    }

    /// The f32 values and shape of tensor `name`, checked against `expected` when given.
    pub fn get(&self, name: &str, expected: Option<&[usize]>) -> Result<(Vec<f32>, Vec<usize>)> {
        let view =
            self.tensors.tensor(name).map_err(|_| ModelError::Missing { path: self.path.into(), name: name.into() })?;
        let shape = view.shape().to_vec();
        if view.dtype() != safetensors::Dtype::F32 || expected.is_some_and(|e| e != shape.as_slice()) {
            return Err(ModelError::Mismatch {
                path: self.path.into(),
                name: name.into(),
                expected: format!("F32 {:?}", expected.unwrap_or(&shape)),
                found: format!("{:?} {:?}", view.dtype(), shape),
            });
        }
        let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        Ok((values, shape))
    }

    /// A tensor as a burn tensor of rank `D`.
    pub fn tensor<const D: usize>(&self, name: &str, expected: [usize; D], device: &Device) -> Result<Tensor<D>> {
        let (values, _) = self.get(name, Some(&expected))?;
        Ok(Tensor::from_data(TensorData::new(values, expected), device))
    }
}

fn load_conv(f: &TensorFile, prefix: &str, conv: &mut Conv2d, device: &Device) -> Result<()> {
    let shape = conv.weight.dims();
    conv.weight = Param::from_tensor(f.tensor(&format!("{prefix}.weight"), shape, device)?);
    conv.bias = Some(Param::from_tensor(f.tensor(&format!("{prefix}.bias"), [shape[0]], device)?));
    Ok(())
}

fn load_deconv(f: &TensorFile, prefix: &str, d: &mut ConvTranspose2d, device: &Device) -> Result<()> {
    let shape = d.weight.dims();
    d.weight = Param::from_tensor(f.tensor(&format!("{prefix}.weight"), shape, device)?);
    d.bias = Some(Param::from_tensor(f.tensor(&format!("{prefix}.bias"), [shape[1]], device)?));
    Ok(())
}

/// The network a file of official weights holds, read from its tensor names (nothing is
/// guessed): ConvLSTM skip cells (`skip1.conv.weight`) are INFER-Skip, a central ConvLSTM
/// (`convlstm.conv.weight`) with 1x1 skips INFER, no ConvLSTM the encoder-decoder; the input
/// channels are `conv1.weight`'s second dimension.
pub fn official_config(path: &Path) -> Result<InferNetConfig> {
    let bytes = read(path)?;
    config_of(&TensorFile::parse(path, &bytes)?)
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| ModelError::Io { path: path.into(), source: e })
}

fn config_of(f: &TensorFile) -> Result<InferNetConfig> {
    let has = |name: &str| f.tensors.tensor(name).is_ok();
    let architecture = match (has("convlstm.conv.weight"), has("skip1.conv.weight"), has("skip1.weight")) {
        (true, true, _) => Architecture::InferSkip,
        (true, false, true) => Architecture::Infer,
        (false, false, true) => Architecture::EncoderDecoder,
        _ => {
            return Err(ModelError::Request(format!(
                "{}: not an official INFER file (no convlstm.conv.weight / skip1.conv.weight / skip1.weight)",
                f.path.display()
            )));
        }
    };
    let conv1 = f
        .tensors
        .tensor("conv1.weight")
        .map_err(|_| ModelError::Missing { path: f.path.into(), name: "conv1.weight".into() })?;
    let in_channels = *conv1.shape().get(1).ok_or_else(|| ModelError::Mismatch {
        path: f.path.into(),
        name: "conv1.weight".into(),
        expected: "a 4-d convolution weight".into(),
        found: format!("{:?}", conv1.shape()),
    })?;
    Ok(InferNetConfig::new(architecture).with_in_channels(in_channels))
}

/// Imports a file of official weights as a checkpoint folder at `out` (config.json and sealed
/// model.bpk) that reads this project's grids: the network from [`official_config`], its
/// first convolution permuted to the grid channel order, and the official decoding (likelihood
/// maps, min-max feedback) on `grid`'s cells. Returns the network's configuration.
pub fn import_checkpoint(
    weights: &Path,
    out: &Path,
    grid_size: usize,
    resolution: f64,
    target_sigma: f64,
) -> Result<crate::config::ModelConfig> {
    let bytes = read(weights)?;
    let f = TensorFile::parse(weights, &bytes)?;
    let net_config = config_of(&f)?;
    let model = crate::config::ModelConfig::new(net_config.clone())
        .with_grid_size(grid_size)
        .with_resolution(resolution)
        .with_target_sigma(target_sigma)
        .with_map(Some(crate::config::MapKind::Likelihood))
        .with_feedback(Some(crate::config::Feedback::MinMax));
    model.validate().map_err(ModelError::Request)?;
    let net = fill(&f, &net_config, InputOrder::Grid, &Device::flex())?;
    let config = crate::config::TrainingConfig::new(model.clone());
    crate::checkpoint::save(out, &config, &net, None, None)?;
    Ok(model)
}

/// Builds the network of `config` and fills it with the PyTorch-named weights of `path`.
///
/// With [`InputOrder::Grid`] the first convolution's input channels are permuted so the
/// network reads this project's grids directly (5-channel networks only).
pub fn load_pytorch(path: &Path, config: &InferNetConfig, order: InputOrder, device: &Device) -> Result<InferNet> {
    let bytes = read(path)?;
    fill(&TensorFile::parse(path, &bytes)?, config, order, device)
}

/// The network of `config` with the weights of an opened file.
fn fill(f: &TensorFile, config: &InferNetConfig, order: InputOrder, device: &Device) -> Result<InferNet> {
    let path = f.path;
    let mut net = config.init(0, device);
    let parts = net.parts_mut();
    load_conv(f, "conv1", parts.conv1, device)?;
    load_conv(f, "conv2", parts.conv2, device)?;
    load_conv(f, "conv3", parts.conv3, device)?;
    if let Some(cell) = parts.lstm {
        load_conv(f, "convlstm.conv", &mut cell.conv, device)?;
    }
    for (name, skip) in [("skip1", parts.skip1), ("skip2", parts.skip2)] {
        match skip {
            Skip::Conv(c) => load_conv(f, name, c, device)?,
            Skip::Lstm(cell) => load_conv(f, &format!("{name}.conv"), &mut cell.conv, device)?,
        }
    }
    for (name, d) in [("deconv3", parts.deconv3), ("deconv2", parts.deconv2), ("deconv1", parts.deconv1)] {
        let d = d.ok_or_else(|| {
            ModelError::Request(format!(
                "{}: the official layout has transposed convolutions; this network upsamples by \
                 nearest-neighbour doubling",
                path.display()
            ))
        })?;
        load_deconv(f, name, d, device)?;
    }
    load_conv(f, "classifier", parts.classifier, device)?;
    if order == InputOrder::Grid {
        if config.in_channels != 5 {
            return Err(ModelError::Request(format!(
                "{}: grid-order import needs a 5-channel network, not {}",
                path.display(),
                config.in_channels
            )));
        }
        let w = parts.conv1.weight.val();
        let cols: Vec<Tensor<4>> = GRID_FROM_OFFICIAL.iter().map(|&k| w.clone().narrow(1, k, 1)).collect();
        parts.conv1.weight = Param::from_tensor(Tensor::cat(cols, 1));
    }
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    const PARITY: &str = "../../shared/data/parity";

    fn parity(file: &str, arch: Architecture, order: InputOrder) -> f32 {
        let device = Device::flex();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(PARITY).join(file);
        let bytes = std::fs::read(&path).expect("parity vectors in ../shared/data/parity");
        let f = TensorFile::parse(&path, &bytes).unwrap();
        let net = load_pytorch(&path, &InferNetConfig::new(arch), order, &device).unwrap();
        let input: Tensor<5> = f.tensor("input", [3, 1, 5, 64, 64], &device).unwrap();
        let expected: Tensor<5> = f.tensor("output", [3, 1, 1, 64, 64], &device).unwrap();
        let mut state = net.zero_state(1, 64, 64, &device);
        let mut worst = 0.0f32;
        for t in 0..3 {
            let mut x = input.clone().narrow(0, t, 1).reshape([1, 5, 64, 64]);
            if order == InputOrder::Grid {
                // Official order -> grid order: grid channel j is official channel GRID_FROM_OFFICIAL[j].
                x = Tensor::cat(GRID_FROM_OFFICIAL.iter().map(|&k| x.clone().narrow(1, k, 1)).collect(), 1);
            }
            let (out, next) = net.forward(x, &state);
            state = next;
            let want = expected.clone().narrow(0, t, 1).reshape([1, 1, 64, 64]);
            let diff: f32 = (out - want).abs().max().into_scalar();
            worst = worst.max(diff);
        }
        worst
    }

    #[test]
    fn infer_reproduces_the_official_outputs() {
        let d = parity("infer_64x64_3frames.safetensors", Architecture::Infer, InputOrder::Official);
        assert!(d < 1e-4, "max |burn - pytorch| = {d}");
    }

    #[test]
    fn infer_skip_reproduces_the_official_outputs_in_both_channel_orders() {
        for order in [InputOrder::Official, InputOrder::Grid] {
            let d = parity("infer_skip_64x64_3frames.safetensors", Architecture::InferSkip, order);
            assert!(d < 1e-4, "{order:?}: max |burn - pytorch| = {d}");
        }
    }

    #[test]
    fn imported_checkpoints_read_their_architecture_from_the_file_and_reproduce_the_outputs() {
        let dir = tempfile::tempdir().unwrap();
        for (file, arch) in [
            ("infer_64x64_3frames.safetensors", Architecture::Infer),
            ("infer_skip_64x64_3frames.safetensors", Architecture::InferSkip),
        ] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(PARITY).join(file);
            let out = dir.path().join(arch.name());
            let model = import_checkpoint(&path, &out, 64, 2.0, 2.0).unwrap();
            assert_eq!((model.net.architecture, model.net.in_channels), (arch, 5));
            // The checkpoint's network is the imported one: same outputs on the parity inputs.
            let (_, net) = crate::checkpoint::load_net(&out, &Device::flex()).unwrap();
            let device = Device::flex();
            let bytes = std::fs::read(&path).unwrap();
            let f = TensorFile::parse(&path, &bytes).unwrap();
            let input: Tensor<5> = f.tensor("input", [3, 1, 5, 64, 64], &device).unwrap();
            let expected: Tensor<5> = f.tensor("output", [3, 1, 1, 64, 64], &device).unwrap();
            let x = input.narrow(0, 0, 1).reshape([1, 5, 64, 64]);
            let x = Tensor::cat(GRID_FROM_OFFICIAL.iter().map(|&k| x.clone().narrow(1, k, 1)).collect(), 1);
            let (y, _) = net.forward(x, &net.zero_state(1, 64, 64, &device));
            let diff: f32 = (y - expected.narrow(0, 0, 1).reshape([1, 1, 64, 64])).abs().max().into_scalar();
            assert!(diff < 1e-4, "{file}: {diff}");
        }
        let junk = dir.path().join("junk.safetensors");
        std::fs::write(&junk, b"not a tensor file").unwrap();
        assert!(official_config(&junk).unwrap_err().to_string().contains("junk.safetensors"));
    }

    #[test]
    fn wrong_architecture_and_corrupt_files_say_what_is_wrong() {
        let device = Device::flex();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(PARITY).join("infer_64x64_3frames.safetensors");
        let err = load_pytorch(&path, &InferNetConfig::new(Architecture::InferSkip), InputOrder::Official, &device)
            .unwrap_err();
        assert!(err.to_string().contains("no tensor named 'skip1.conv.weight'"), "{err}");
        let err = load_pytorch(
            &path,
            &InferNetConfig::new(Architecture::Infer).with_in_channels(4),
            InputOrder::Official,
            &device,
        )
        .unwrap_err();
        assert!(
            err.to_string()
                .contains("tensor 'conv1.weight' is F32 [16, 5, 3, 3], this network needs F32 [16, 4, 3, 3]"),
            "{err}"
        );
        let dir = tempfile::tempdir().unwrap();
        let cut = dir.path().join("cut.safetensors");
        std::fs::write(&cut, &std::fs::read(&path).unwrap()[..1000]).unwrap();
        let err =
            load_pytorch(&cut, &InferNetConfig::new(Architecture::Infer), InputOrder::Official, &device).unwrap_err();
        assert!(err.to_string().contains("corrupt or truncated safetensors file"), "{err}");
    }
}

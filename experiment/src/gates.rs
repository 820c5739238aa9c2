//! The gates CI runs: a model's transfer to a shifted domain, within bounds.

use std::path::PathBuf;

use anyhow::Context;

use infer_eval::transfer::Domain;
use infer_eval::{Protocol, TransferBounds, TransferCheck};

use crate::LoadedScenes;
use crate::evaluation::args::{EvalArgs, predictor_from_spec, score};
use crate::options::{DataArgs, KittiArgs, named};

/// A transfer gate: a model's ADE on a shifted domain against its reference domain, with
/// bounds (`infer check transfer`'s flags are its fields).
#[derive(clap::Args, Debug)]
pub struct TransferArgs {
    /// A baseline (`cv`, `ctrv`, `markov`) or a checkpoint folder (config.json + model.bpk).
    #[arg(long, value_name = "NAME|DIR")]
    pub model: String,
    /// The scenes of both domains (unless --test-data).
    #[command(flatten)]
    pub data: DataArgs,
    /// Take the shifted domain's scenes from this dataset (`kitti` or a synthetic folder)
    /// instead of --data.
    #[arg(long, value_name = "kitti|DIR")]
    pub test_data: Option<String>,
    /// The domain the model is meant for (the reference).
    #[arg(long, value_name = "rht|lht|RATEhz", default_value = "rht")]
    pub train_domain: Domain,
    /// The shifted domain.
    #[arg(long, value_name = "rht|lht|RATEhz", default_value = "lht")]
    pub test_domain: Domain,
    /// Fail when shifted ADE > ratio x reference ADE at any horizon.
    #[arg(long, value_name = "R")]
    pub max_ratio: Option<f64>,
    /// Fail when shifted ADE > reference ADE + gap (metres) at any horizon.
    #[arg(long, value_name = "METRES", alias = "max-gap")]
    pub max_gap_m: Option<f64>,
    /// Future information (see `infer eval --help`).
    #[arg(long, default_value = "paper", value_parser = named::<Protocol>())]
    pub protocol: Protocol,
    /// Which trajectories are scored.
    #[arg(long, default_value = "paper", value_parser = named::<infer_eval::EpisodeFilter>())]
    pub filter: infer_eval::EpisodeFilter,
    /// Folds of the trajectory split (with --only-fold: score a checkpoint's held-out fold).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Score only this fold.
    #[arg(long, value_name = "FOLD")]
    pub only_fold: Option<usize>,
    /// Seed of the fold assignment (as `infer eval --fold-seed`).
    #[arg(long, default_value_t = 0)]
    pub fold_seed: u64,
    /// Seed of the bootstrap (as `infer eval --bootstrap-seed`).
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Also write the check as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

impl TransferArgs {
    /// The gate of `model` on the KITTI folder, right- against left-hand traffic, with these
    /// bounds and every other setting at its default (what the demo runs).
    pub fn on_kitti(
        model: &str,
        kitti: &KittiArgs,
        only_fold: Option<usize>,
        max_ratio: Option<f64>,
        max_gap_m: Option<f64>,
    ) -> Self {
        use infer_sim::Handedness;
        TransferArgs {
            model: model.to_string(),
            data: DataArgs { data: "kitti".into(), kitti: kitti.clone() },
            test_data: None,
            train_domain: Domain::Traffic(Handedness::Right),
            test_domain: Domain::Traffic(Handedness::Left),
            max_ratio,
            max_gap_m,
            protocol: Protocol::Paper,
            filter: infer_eval::EpisodeFilter::PAPER,
            folds: 5,
            only_fold,
            fold_seed: 0,
            bootstrap_seed: 0,
            json: None,
        }
    }
}

/// Measures the gate the arguments describe.
pub fn gate(args: &TransferArgs) -> anyhow::Result<TransferCheck> {
    // Checked before any data is read: a bound that cannot be measured against is a usage error.
    let bounds = TransferBounds::new(args.max_ratio, args.max_gap_m)?;
    let (scenes, name) = args.data.load()?;
    let (test_scenes, test_name) = match &args.test_data {
        Some(d) => DataArgs { data: d.clone(), kitti: args.data.kitti.clone() }.load()?,
        None => (scenes.clone(), name.clone()),
    };
    let reference = args.train_domain.apply(&scenes).context("the reference domain")?;
    let shifted = args.test_domain.apply(&test_scenes).context("the shifted domain")?;

    let mut eval = EvalArgs::defaults();
    eval.protocol = args.protocol;
    eval.filter = args.filter;
    eval.folds = args.folds;
    eval.only_fold = args.only_fold;
    eval.fold_seed = args.fold_seed;
    eval.bootstrap_seed = args.bootstrap_seed;
    eval.bootstrap = 200;
    let predictor = predictor_from_spec(&args.model, &mut eval)?;
    let (ref_name, shift_name) = (args.train_domain.name(), args.test_domain.name());
    // Folds come from the data before either shift, so `--only-fold` is the same vehicles in both.
    let reference = LoadedScenes {
        scenes: reference,
        name: format!("{name} as {ref_name}"),
        fold_reference: Some(scenes),
        ..Default::default()
    };
    let shifted = LoadedScenes {
        scenes: shifted,
        name: format!("{test_name} as {shift_name}"),
        fold_reference: Some(test_scenes),
        ..Default::default()
    };
    let a = score(&eval, &reference, predictor.as_ref())?.0;
    let b = score(&eval, &shifted, predictor.as_ref())?.0;
    Ok(TransferCheck::new(&a, &b, &ref_name, &shift_name, bounds))
}

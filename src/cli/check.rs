//! `infer check`: gates for CI. Exit 0 within the bounds, 1 outside them (with the reason),
//! 2 on an error.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use infer_eval::transfer::Domain;
use infer_eval::{TransferBounds, TransferCheck};

use super::DataArgs;
use super::eval::{EvalArgs, FilterArg, score};
use infer_eval::Protocol;
use infer_experiment::LoadedScenes;

#[derive(Subcommand, Debug)]
pub enum CheckCommand {
    /// Fail when a model's ADE on a shifted domain (other traffic handedness, other frame
    /// rate) degrades beyond a ratio or a gap, at any horizon, relative to its reference domain.
    ///
    /// Domains: `rht` / `lht` (the data as right- or left-hand traffic: scenes of the other
    /// handedness are mirrored) or a frame rate such as `5hz` or `15hz` (scenes resampled to
    /// it: thinned for integer factors, interpolated otherwise). `--test-data` takes the shifted domain from
    /// another dataset (for instance a synthetic set generated at 15 Hz).
    ///
    /// Example for CI: `infer check transfer --model runs/a/best --train-domain rht
    /// --test-domain lht --max-ratio 1.2 --max-gap-m 0.5` exits 1 and prints the failing horizons
    /// when left-hand ADE exceeds either bound.
    #[command(
        after_help = "Examples:\n  infer check transfer --model cv --train-domain rht --test-domain lht --max-ratio 1.05 --max-gap-m 0.05\n  infer check transfer --model models/infer-skip-mean-position-kitti-64 --only-fold 0 --train-domain 10hz --test-domain 5hz --max-ratio 1.10\n  infer check transfer --model runs/a/best --data out/rht --test-data out/lht --train-domain rht --test-domain lht --max-gap-m 0.1"
    )]
    Transfer(TransferArgs),
}

#[derive(Args, Debug)]
pub struct TransferArgs {
    /// A baseline (`cv`, `ctrv`, `markov`) or a checkpoint folder (config.json + model.bpk).
    #[arg(long, value_name = "NAME|DIR")]
    model: String,
    #[command(flatten)]
    data: DataArgs,
    /// Take the shifted domain's scenes from this dataset (`kitti` or a synthetic folder)
    /// instead of --data.
    #[arg(long, value_name = "kitti|DIR")]
    test_data: Option<String>,
    /// The domain the model is meant for (the reference).
    #[arg(long, value_name = "rht|lht|RATEhz", default_value = "rht")]
    train_domain: Domain,
    /// The shifted domain.
    #[arg(long, value_name = "rht|lht|RATEhz", default_value = "lht")]
    test_domain: Domain,
    /// Fail when shifted ADE > ratio x reference ADE at any horizon.
    #[arg(long, value_name = "R")]
    max_ratio: Option<f64>,
    /// Fail when shifted ADE > reference ADE + gap (metres) at any horizon.
    #[arg(long, value_name = "METRES", alias = "max-gap")]
    max_gap_m: Option<f64>,
    /// Future information (see `infer eval --help`).
    #[arg(long, default_value = "paper", value_parser = super::named::<Protocol>())]
    protocol: Protocol,
    /// Which trajectories are scored.
    #[arg(long, value_enum, default_value_t = FilterArg::Paper)]
    filter: FilterArg,
    /// Folds of the trajectory split (with --only-fold: score a checkpoint's held-out fold).
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Score only this fold.
    #[arg(long, value_name = "FOLD")]
    only_fold: Option<usize>,
    /// Seed of the fold assignment (as `infer eval --fold-seed`).
    #[arg(long, default_value_t = 0)]
    fold_seed: u64,
    /// Seed of the bootstrap (as `infer eval --bootstrap-seed`).
    #[arg(long, default_value_t = 0)]
    bootstrap_seed: u64,
    /// Also write the check as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub fn run(cmd: CheckCommand) -> anyhow::Result<i32> {
    match cmd {
        CheckCommand::Transfer(a) => transfer(a),
    }
}

impl TransferArgs {
    /// The gate of `model` on the KITTI folder, right- against left-hand traffic, with these
    /// bounds and every other setting at its default (what the demo runs).
    pub fn on_kitti(
        model: &str,
        kitti: &super::KittiArgs,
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
            filter: FilterArg::Paper,
            folds: 5,
            only_fold,
            fold_seed: 0,
            bootstrap_seed: 0,
            json: None,
        }
    }
}

fn transfer(args: TransferArgs) -> anyhow::Result<i32> {
    let check = gate(&args)?;
    print!("{}", check.to_table());
    if let Some(p) = &args.json {
        super::write_atomic(p, &serde_json::to_string_pretty(&check)?)?;
    }
    Ok(if check.passed() { 0 } else { 1 })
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
    let predictor = super::eval::predictor_from_spec(&args.model, &mut eval)?;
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

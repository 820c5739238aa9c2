//! `infer check`: gates for CI. Exit 0 within the bounds, 1 outside them (with the reason),
//! 2 on an error.

use clap::Subcommand;

pub use infer_experiment::gates::{TransferArgs, gate};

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

pub fn run(cmd: CheckCommand) -> anyhow::Result<i32> {
    match cmd {
        CheckCommand::Transfer(a) => transfer(a),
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

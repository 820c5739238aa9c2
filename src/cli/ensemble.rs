//! `infer ensemble --out DIR CHECKPOINT...`: several trained networks as one model, optionally
//! blended with a baseline by weights fitted on the members' validation fold.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use infer_experiment::ensemble;

#[derive(Args, Debug)]
pub struct EnsembleArgs {
    /// The member checkpoint folders (each with config.json and model.bpk), e.g. the `best/`
    /// folders of runs trained with different `--seed`s. They must share the data split and
    /// held-out fold, so the ensemble is scored where none of them trained.
    #[arg(value_name = "CHECKPOINT", required = true)]
    members: Vec<PathBuf>,
    /// Ensemble folder to write (ensemble.json and a copy of each member); refused if it exists.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Also average each member with its prediction on the mirrored scene (test-time
    /// mirroring: twice the inference time; for networks trained with mirror augmentation, which
    /// have no reason to prefer a side).
    #[arg(long)]
    mirror_average: bool,
    /// Blend the members' average with this baseline (`cv`, `ctrv`, `markov`, `frozen`): at
    /// each second ahead the position is (1 - w) x the average + w x the baseline's, one weight
    /// w per second fitted on the members' validation fold (never their held-out fold), so
    /// where the networks and the baseline err differently the blend is better than either.
    /// Reads --data (the scenes they were trained on); the fit is printed and kept in
    /// ensemble.json.
    #[arg(long, value_name = "BASELINE")]
    blend: Option<String>,
    #[command(flatten)]
    data: super::DataArgs,
}

pub fn run(args: EnsembleArgs) -> anyhow::Result<i32> {
    // Refused before the fit, which takes minutes.
    anyhow::ensure!(!args.out.exists(), "{}: exists; name a new folder", args.out.display());
    let blend = match &args.blend {
        None => None,
        Some(name) => Some(ensemble::fit_and_show(
            &args.members,
            args.mirror_average,
            ensemble::parse_baseline(name)?,
            &args.data.source(),
        )?),
    };
    let config = infer_model::ensemble::create(&args.out, &args.members, args.mirror_average, blend)
        .with_context(|| format!("writing the ensemble {}", args.out.display()))?;
    println!(
        "wrote {} ({} members: {}{}{}); every command that reads a checkpoint reads it, e.g.\n  infer eval --model {}",
        args.out.display(),
        config.members.len(),
        config.members.join(", "),
        if config.mirror_average { "; each averaged with its mirror image" } else { "" },
        config.blend.as_ref().map_or(String::new(), |b| format!("; blended with {}", b.baseline)),
        args.out.display()
    );
    Ok(0)
}

//! `infer ensemble --out DIR CHECKPOINT...`: several trained networks as one model, optionally
//! blended with a baseline by weights fitted on the members' validation fold.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use infer_experiment::{Baseline, NetworkOptions};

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
        Some(name) => Some(fit(&args.members, args.mirror_average, parse_baseline(name)?, &args.data)?),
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

/// The baseline `--blend` names.
pub fn parse_baseline(name: &str) -> anyhow::Result<Baseline> {
    Baseline::named(name).with_context(|| format!("--blend {name:?}: not a baseline ({})", Baseline::names()))
}

/// Fits the blend of `members` (their average, each with its mirror image when
/// `mirror_average`) with `baseline` on their validation fold of `data`, printing the fit.
pub fn fit(
    members: &[PathBuf],
    mirror_average: bool,
    baseline: Baseline,
    data: &super::DataArgs,
) -> anyhow::Result<infer_model::ensemble::BlendConfig> {
    let bar = indicatif::ProgressBar::new_spinner().with_message("fitting the blend on the members' validation tracks");
    bar.enable_steady_tick(std::time::Duration::from_millis(250));
    let fitted = infer_experiment::ensemble::fit_blend(
        members,
        mirror_average,
        baseline,
        &data.source(),
        &NetworkOptions::default(),
        &|| {},
    );
    bar.finish_and_clear();
    let (blend, fit) = fitted?;
    println!("{}", fit_table(&fit, baseline.name()));
    Ok(blend)
}

/// The fit as a table: the baseline's weight and the ADEs at each second, the blend's also
/// with each track left out of its fit.
fn fit_table(fit: &infer_eval::BlendFit, baseline: &str) -> String {
    let mut t = format!(
        "blend fitted on {} validation tracks (top-1 ADE, m; \"left out\": each track scored by weights fitted on the others)\n{:>7}  {:>14}  {:>8}  {:>8}  {:>8}  {:>8}\n",
        fit.tracks,
        "ahead",
        format!("weight of {baseline}"),
        "networks",
        baseline,
        "blend",
        "left out"
    );
    for (s, w) in fit.weights_per_s.iter().enumerate() {
        let left_out = fit.left_out_ade.as_ref().map_or("-".to_string(), |a| format!("{:.3}", a[s]));
        t += &format!(
            "{:>5} s  {w:>14.2}  {:>8.3}  {:>8.3}  {:>8.3}  {left_out:>8}\n",
            s + 1,
            fit.model_ade[s],
            fit.baseline_ade[s],
            fit.blend_ade[s]
        );
    }
    t.trim_end().to_string()
}

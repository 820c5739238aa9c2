//! `infer compare A B`: two predictors on the same tracks, paired.

use anyhow::Context;
use clap::Args;

use super::eval::{EvalArgs, load_scenes, predictor_from_spec, tracks_bar};
use super::write_atomic;

/// Two models, each a baseline name or a checkpoint folder, and the scoring options of
/// `infer eval` (data, protocol, folds, `--only-fold`, domains, inputs, ...).
#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Model A: a baseline (`cv`, `ctrv`, `markov`, `frozen`) or a checkpoint folder.
    a: String,
    /// Model B, the same way.
    b: String,
    #[command(flatten)]
    eval: EvalArgs,
}

pub fn run(args: CompareArgs) -> anyhow::Result<i32> {
    anyhow::ensure!(
        args.eval.checkpoint.is_none(),
        "infer compare takes its two models as arguments (a baseline name or a checkpoint folder), not --checkpoint"
    );
    // Options of `infer eval` that describe one model's output have no meaning for a pair;
    // refusing them beats ignoring them (a user asking for a file must not get none).
    for (given, option) in [
        (args.eval.model.is_some(), "--model"),
        (args.eval.predictions.is_some(), "--predictions"),
        (args.eval.per_track.is_some(), "--per-track"),
        (args.eval.save_predictions.is_some(), "--save-predictions"),
    ] {
        anyhow::ensure!(
            !given,
            "infer compare does not take {option}: name the two models as arguments (a predictions file is one) \
             and run `infer eval {option} ...` for one model's per-track results or predictions"
        );
    }
    let loaded = load_scenes(&args.eval)?;
    let (mut ea, mut eb) = (args.eval.clone(), args.eval.clone());
    let a = predictor_from_spec(&args.a, &mut ea).with_context(|| format!("model A ({})", args.a))?;
    let b = predictor_from_spec(&args.b, &mut eb).with_context(|| format!("model B ({})", args.b))?;
    let scoring = args.eval.scoring();
    let bar = tracks_bar(2 * scoring.tracks(&loaded)?, "A and B");
    let mut cmp = scoring.compare(&loaded, a.as_ref(), b.as_ref(), &|| bar.inc())?;
    bar.finish();
    // Name the models as the user did (two checkpoints of one architecture would both read
    // "infer-skip" otherwise).
    (cmp.a, cmp.b) = (label(&args.a, &cmp.a), label(&args.b, &cmp.b));
    print!("{}", cmp.to_table());
    if let Some(p) = &args.eval.json {
        write_atomic(p, &serde_json::to_string_pretty(&cmp)?)?;
    }
    if let Some(p) = &args.eval.markdown {
        write_atomic(p, &cmp.to_markdown())?;
    }
    Ok(0)
}

fn label(spec: &str, name: &str) -> String {
    if spec == name { name.to_string() } else { format!("{name} ({spec})") }
}

//! `infer eval`: its flags are [`EvalArgs`]'s fields; this scores and writes the outputs.

use infer_eval::{AdeReport, Predictor};
pub use infer_experiment::evaluation::args::{EvalArgs, load_scenes, predictor_from_spec, score, tracks_bar};

use super::write_atomic;

pub fn run(args: EvalArgs) -> anyhow::Result<i32> {
    // The file name is checked before scoring, so a typo costs nothing.
    let per_track = match &args.per_track {
        None => None,
        Some(p) => match p.extension().and_then(|e| e.to_str()) {
            Some(ext @ ("csv" | "json")) => Some((p.clone(), ext == "csv")),
            _ => anyhow::bail!("--per-track {}: name a .csv or .json file", p.display()),
        },
    };
    let request = args.request()?;
    let predictor = request.predictor(args.device.device()?)?;
    let loaded = request.scenes()?;
    // Predictions are kept only when asked for: the recorder converts and stores every one.
    let recorder = args.save_predictions.as_ref().map(|_| infer_eval::external::Recorder::new(predictor.as_ref()));
    let (report, tracks) =
        score(&args, &loaded, recorder.as_ref().map_or(predictor.as_ref(), |r| r as &dyn Predictor))?;
    print!("{}", report.to_table());
    write_outputs(&args, &report)?;
    if let (Some(path), Some(r)) = (&args.save_predictions, &recorder) {
        write_atomic(path, &r.to_json())?;
    }
    if let Some((path, csv)) = per_track {
        let text = if csv {
            infer_eval::tracks_csv(&tracks, &request.scoring.suite.horizons_s)
        } else {
            request.track_results(&report, tracks).to_json()
        };
        write_atomic(&path, &text)?;
    }
    Ok(0)
}

fn write_outputs(args: &EvalArgs, report: &AdeReport) -> anyhow::Result<()> {
    if let Some(p) = &args.json {
        write_atomic(p, &report.to_json())?;
    }
    if let Some(p) = &args.markdown {
        write_atomic(p, &report.to_markdown())?;
    }
    Ok(())
}

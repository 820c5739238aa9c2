//! Fitting an ensemble's blend with a baseline on its members' validation tracks.

use std::path::PathBuf;

use anyhow::Context;

use infer_eval::{BlendFit, SuiteConfig};
use infer_model::ensemble::BlendConfig;

use crate::evaluation::{Baseline, DataSource, NetworkOptions, network_config};
use crate::training::training_split;

/// Fits the weights by which the average of `members` (each also with its mirror image when
/// `mirror_average`) is blended with `baseline` ([`infer_eval::Blended`]), on the members'
/// validation fold of `data` (the scenes they were trained on), one weight per second of the
/// scored future. The members' held-out fold is never read, so the blended model may still be
/// scored there. Returns the blend to write into `ensemble.json` and what it scored.
pub fn fit_blend(
    members: &[PathBuf],
    mirror_average: bool,
    baseline: Baseline,
    data: &DataSource,
    net: &NetworkOptions,
    progress: &(dyn Fn() + Sync),
) -> anyhow::Result<(BlendConfig, BlendFit)> {
    anyhow::ensure!(!members.is_empty(), "a blend needs at least one member checkpoint");
    if let Some(e) = members.iter().find(|m| infer_model::ensemble::is_ensemble(m)) {
        anyhow::bail!("{}: an ensemble, not a network checkpoint; name its members", e.display());
    }
    let first = &members[0];
    let cfg = network_config(first)?;
    let rec = cfg.data.clone().with_context(|| format!("{}: the checkpoint records no data split", first.display()))?;
    let val_fold =
        rec.val_fold.with_context(|| format!("{}: trained without a validation fold to fit on", first.display()))?;
    let (scenes, dataset) = data.load()?;
    anyhow::ensure!(
        rec.dataset == dataset,
        "{} was trained on {}, but the data given is {dataset}",
        first.display(),
        rec.dataset
    );
    let (_, validation) = training_split(&scenes, &rec)?;
    anyhow::ensure!(!validation.is_empty(), "{}: no validation tracks in fold {val_fold}", first.display());
    // Scoring needs the first hypothesis only: one rollout each.
    let one = NetworkOptions { rollouts: 1, ..net.clone() };
    let loaded = members
        .iter()
        .map(|m| crate::evaluation::ModelSpec::Checkpoint(m.clone()).load(None, &one))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let model = infer_eval::Averaged::new(loaded, mirror_average);
    let seconds = rec.filter.future_s.ceil().max(1.0) as usize;
    let suite = SuiteConfig::new(cfg.protocol);
    let fit = infer_eval::fit_blend(&model, &*baseline.predictor(), &scenes, &validation, &suite, seconds, progress)?;
    let blend = BlendConfig {
        baseline: baseline.name().to_string(),
        weights_per_s: fit.weights_per_s.clone(),
        fitted_on: format!(
            "validation fold {val_fold} of {} ({} tracks, {} protocol): top-1 ADE at 1..{seconds} s model [{}], {} [{}], blend [{}] m{}",
            rec.dataset,
            fit.tracks,
            cfg.protocol.name(),
            metres(&fit.model_ade),
            baseline.name(),
            metres(&fit.baseline_ade),
            metres(&fit.blend_ade),
            fit.left_out_ade
                .as_ref()
                .map_or(String::new(), |a| format!(" (each track left out of the fit: [{}] m)", metres(a)))
        ),
    };
    Ok((blend, fit))
}

fn metres(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", ")
}

/// The baseline a `--blend` names.
pub fn parse_baseline(name: &str) -> anyhow::Result<Baseline> {
    Baseline::named(name).with_context(|| format!("--blend {name:?}: not a baseline ({})", Baseline::names()))
}

/// [`fit_blend`] with the networks on the CPU and a spinner, printing the fit as a table.
pub fn fit_and_show(
    members: &[PathBuf],
    mirror_average: bool,
    baseline: Baseline,
    data: &DataSource,
) -> anyhow::Result<BlendConfig> {
    let bar = indicatif::ProgressBar::new_spinner().with_message("fitting the blend on the members' validation tracks");
    bar.enable_steady_tick(std::time::Duration::from_millis(250));
    let fitted = fit_blend(members, mirror_average, baseline, data, &NetworkOptions::default(), &|| {});
    bar.finish_and_clear();
    let (blend, fit) = fitted?;
    println!("{}", fit_table(&fit, baseline.name()));
    Ok(blend)
}

/// The fit as a table: the baseline's weight and the ADEs at each second, the blend's also
/// with each track left out of its fit.
pub fn fit_table(fit: &BlendFit, baseline: &str) -> String {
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

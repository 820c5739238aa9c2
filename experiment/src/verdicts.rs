//! One line per question a sweep answers, each a paired comparison over the same vehicles:
//! does transfer to the other handedness hold (left- against right-hand cells of one model, or
//! right- against left-hand for a model whose domain says `lht`), does a frame rate transfer
//! (each rate against the one the model's domain names, else the first listed), and what each
//! input channel is worth (a cell without it against the cell with all). Every line gives both ADEs, their ratio, and the
//! mean per-track difference with a bootstrap 95% interval, so "holds" means the interval.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use infer_eval::metrics::bootstrap_paired;

use crate::cells::{CellResult, CellTrack};

/// Fewer paired tracks than this give a verdict of "too few tracks": a bootstrap over a
/// handful of tracks gives intervals far narrower than the truth.
pub const MIN_TRACKS: usize = 10;

/// The question a verdict answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Question {
    /// Left- against right-hand traffic.
    Handedness,
    /// Another frame rate against the model's own (or the first listed).
    FrameRate,
    /// A channel removed against all channels.
    Channel,
    /// One model against another on the same cells (a sweep's `[[compare]]`): a network
    /// against constant velocity, one trained without a channel against one with all, ...
    Models,
}

/// A sweep's `[[compare]]`: `model` against `against` on every setting both were scored on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// The compared model's name (a `[[model]]` name).
    pub model: String,
    /// The reference model's name.
    pub against: String,
}

/// One paired comparison of two cells of the same model and test set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// What it answers.
    pub question: Question,
    /// The model.
    pub model: String,
    /// The test set and the settings both cells share.
    pub context: String,
    /// The reference cell's label (`rht`, `10hz`, `all`) and the compared one's.
    pub reference: String,
    /// The compared cell's label.
    pub compared: String,
    /// Horizon, seconds (the longest both reach).
    pub horizon_s: f64,
    /// Tracks paired.
    pub n_tracks: usize,
    /// Mean top-1 ADE of the reference and the compared cell over the paired tracks.
    pub ade: (f64, f64),
    /// Compared minus reference, mean over tracks, and its 95% interval (resampling the
    /// tracks' sequences where they come from several, [`bootstrap_paired`]).
    pub difference: (f64, f64, f64),
    /// Where either model has several training seeds: compared minus reference over the
    /// seeds' own mean ADEs, with its 95% Welch interval (a model of one seed or a baseline
    /// counts as fixed), so run-to-run variation is measured beside the tracks'. `None` when
    /// neither has two seeds.
    #[serde(default)]
    pub seed_difference: Option<(f64, f64, f64)>,
    /// Training seeds of the reference and of the compared model (1 for a baseline).
    #[serde(default = "one_each")]
    pub seeds: (usize, usize),
}

fn one_each() -> (usize, usize) {
    (1, 1)
}

impl Verdict {
    /// The compared cell's ADE over the reference's.
    pub fn ratio(&self) -> f64 {
        self.ade.1 / self.ade.0
    }

    /// `Some(true)` when the compared cell is clearly worse (interval above zero), `Some(false)`
    /// when clearly better, `None` when the interval includes zero or there are too few tracks
    /// ([`MIN_TRACKS`]) for a bootstrap interval to mean anything.
    ///
    /// With several training seeds both intervals must agree: a difference clear over tracks
    /// but within the seeds' spread is run-to-run variation, not an effect.
    pub fn worse(&self) -> Option<bool> {
        let side = |(_, lo, hi): (f64, f64, f64)| {
            if lo > 0.0 {
                Some(true)
            } else if hi < 0.0 {
                Some(false)
            } else {
                None
            }
        };
        if self.n_tracks < MIN_TRACKS {
            return None;
        }
        let tracks = side(self.difference);
        match self.seed_difference {
            None => tracks,
            Some(seeds) => tracks.filter(|t| side(seeds) == Some(*t)),
        }
    }

    /// What is compared: `rht to lht transfer`, `10hz to 5hz`, `no-road against all`.
    pub fn subject(&self) -> String {
        match self.question {
            Question::Handedness => format!("{} to {} transfer", self.reference, self.compared),
            Question::FrameRate => format!("{} to {}", self.reference, self.compared),
            Question::Channel => format!("{} against {}", self.compared, self.reference),
            Question::Models => format!("against {}", self.reference),
        }
    }

    /// The answer the interval gives.
    pub fn answer(&self) -> String {
        if self.n_tracks < MIN_TRACKS {
            return format!("too few tracks to tell (under {MIN_TRACKS})");
        }
        let d = self.difference.0;
        match (self.question, self.worse()) {
            (Question::Handedness, None) => "holds (no difference shown)".to_string(),
            (Question::Handedness, Some(true)) => format!("fails: {} is worse", self.compared),
            (Question::Handedness, Some(false)) => format!("holds: {} is better", self.compared),
            (Question::FrameRate, None) => "no difference shown".to_string(),
            (Question::FrameRate, Some(true)) => format!("worse at {}", self.compared),
            (Question::FrameRate, Some(false)) => format!("better at {}", self.compared),
            (Question::Channel, None) => "the channel's worth is not distinguishable from zero".to_string(),
            (Question::Channel, Some(true)) => format!("the channel is worth {d:.2} m"),
            (Question::Channel, Some(false)) => format!("removing it helps by {:.2} m", -d),
            (Question::Models, None) => "no difference shown".to_string(),
            (Question::Models, Some(true)) => format!("worse by {d:.2} m"),
            (Question::Models, Some(false)) => format!("better by {:.2} m", -d),
        }
    }

    /// The difference with its interval over tracks: `+0.09 [+0.02, +0.16]`.
    pub fn difference_text(&self) -> String {
        let (d, lo, hi) = self.difference;
        format!("{d:+.2} [{lo:+.2}, {hi:+.2}]")
    }

    /// The difference over training seeds with its interval, `+0.06 [-0.12, +0.24] m over 3 / 3
    /// seeds`; empty without several seeds.
    pub fn seed_text(&self) -> String {
        self.seed_difference.map_or(String::new(), |(d, lo, hi)| {
            format!("{d:+.2} [{lo:+.2}, {hi:+.2}] m over {} / {} seeds", self.seeds.0, self.seeds.1)
        })
    }

    /// The one-line verdict.
    pub fn line(&self) -> String {
        let seeds = if self.seed_difference.is_some() { format!("; {}", self.seed_text()) } else { String::new() };
        format!(
            "{}, {} on {}: {}; ADE at {} s {:.2} ({}) vs {:.2} ({}) m, ratio {:.2}, difference {} m over {} tracks{seeds}",
            self.model,
            self.subject(),
            self.context,
            self.answer(),
            self.horizon_s,
            self.ade.0,
            self.reference,
            self.ade.1,
            self.compared,
            self.ratio(),
            self.difference_text(),
            self.n_tracks
        )
    }
}

/// Every verdict a sweep's cells support (cells need their per-track results), in cell order.
pub fn verdicts(cells: &[CellResult], bootstrap: usize, seed: u64) -> Vec<Verdict> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for question in [Question::Handedness, Question::FrameRate, Question::Channel] {
        // Cells that agree on everything but the compared setting, in cell order.
        let mut groups: BTreeMap<(usize, [String; 5]), Vec<&CellResult>> = BTreeMap::new();
        let mut first_seen: BTreeMap<[String; 5], usize> = BTreeMap::new();
        for c in cells {
            let x = &c.cell;
            let key = match question {
                Question::Handedness => [&x.model, &x.test_set, &x.frame_rate, &x.channels, &x.inputs],
                Question::FrameRate => [&x.model, &x.test_set, &x.handedness, &x.channels, &x.inputs],
                Question::Channel => [&x.model, &x.test_set, &x.handedness, &x.frame_rate, &x.inputs],
                // Across models: only where the sweep asks, in `comparisons`.
                Question::Models => continue,
            }
            .map(String::clone);
            let n = first_seen.len();
            let order = *first_seen.entry(key.clone()).or_insert(n);
            groups.entry((order, key)).or_default().push(c);
        }
        for ((_, key), cells) in groups {
            let setting = |c: &CellResult| match question {
                Question::Handedness => c.cell.handedness.clone(),
                Question::FrameRate => c.cell.frame_rate.clone(),
                Question::Channel => c.cell.channels.clone(),
                Question::Models => c.cell.model.clone(),
            };
            // The model's own domain is the reference: its handedness (right-hand unless the
            // domain says `lht`) and its rate (the first listed unless the domain names one).
            let names = |c: &CellResult, word: &str| c.cell.model_domain.split_whitespace().any(|w| w == word);
            let home = if cells.first().is_some_and(|c| names(c, "lht")) { "lht" } else { "rht" };
            let reference = match question {
                Question::Handedness => cells.iter().find(|c| c.cell.handedness == home),
                Question::FrameRate => cells.iter().find(|c| names(c, &c.cell.frame_rate)).or_else(|| cells.first()),
                Question::Channel => cells.iter().find(|c| c.cell.channels == "all"),
                Question::Models => None,
            };
            let Some(reference) = reference else { continue };
            for other in cells.iter().filter(|c| setting(c) != setting(reference)) {
                if question == Question::Handedness && !matches!(other.cell.handedness.as_str(), "rht" | "lht") {
                    continue;
                }
                // The shared settings: key[3] is the channel set except for the channel question.
                let context = match question {
                    Question::Channel => format!("{} ({}, {}, {})", key[1], key[2], key[3], key[4]),
                    _ => format!("{} ({}, {} channels, {})", key[1], key[2], key[3], key[4]),
                };
                // The longest horizon both reach.
                let Some(&h) = shared_horizons(reference, other).last() else { continue };
                let (a, b) = (setting(reference), setting(other));
                out.extend(paired(question, &key[0], context, reference, other, a, b, h, bootstrap, &mut rng));
            }
        }
    }
    out
}

/// One verdict per `[[compare]]` entry, setting both of its models were scored on (the same
/// test set, handedness, rate, channels and inputs) and horizon, in cell order; a name that is no
/// model of the sweep is an error naming the entry.
pub fn comparisons(
    cells: &[CellResult],
    entries: &[Comparison],
    bootstrap: usize,
    seed: u64,
) -> anyhow::Result<Vec<Verdict>> {
    // Seeded apart from `verdicts`, so adding a comparison leaves the other intervals alone.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x636f_6d70);
    let mut out = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        for name in [&e.model, &e.against] {
            anyhow::ensure!(
                cells.iter().any(|c| &c.cell.model == name),
                "`compare` {}: {name:?} is not a model of the sweep",
                i + 1
            );
        }
        for b in cells.iter().filter(|c| c.cell.model == e.model) {
            let settings = |c: &CellResult| {
                let x = &c.cell;
                [x.test_set.clone(), x.handedness.clone(), x.frame_rate.clone(), x.channels.clone(), x.inputs.clone()]
            };
            let Some(a) = cells.iter().find(|c| c.cell.model == e.against && settings(c) == settings(b)) else {
                continue;
            };
            let [t, h, r, c, inputs] = settings(b);
            let context = format!("{t} ({h}, {r}, {c} channels, {inputs})");
            // Every horizon: a network and a baseline differ most by horizon.
            for h in shared_horizons(a, b) {
                let (reference, compared) = (e.against.clone(), e.model.clone());
                let v = paired(
                    Question::Models,
                    &e.model,
                    context.clone(),
                    a,
                    b,
                    reference,
                    compared,
                    h,
                    bootstrap,
                    &mut rng,
                );
                out.extend(v);
            }
        }
    }
    Ok(out)
}

/// Which model is best in one setting of one test set (the models ranked by top-1 ADE at the
/// longest horizon every one of them reaches), and whether the best is clearly ahead of the
/// next by a paired interval over the same vehicles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standing {
    /// The test set.
    pub test_set: String,
    /// The setting the models share: handedness, rate, channels and inputs.
    pub setting: String,
    /// Horizon of the ranking, seconds.
    pub horizon_s: f64,
    /// Every model of the setting with its mean top-1 ADE there, best first.
    pub ranking: Vec<(String, f64)>,
    /// The best against the next (best minus next, so negative when it leads); `None` with a
    /// single model or fewer than two paired tracks.
    pub best_vs_next: Option<Verdict>,
}

impl Standing {
    /// The best model's name.
    pub fn best(&self) -> &str {
        &self.ranking[0].0
    }

    /// What the paired interval says about the lead.
    pub fn answer(&self) -> String {
        match &self.best_vs_next {
            None if self.ranking.len() < 2 => "the only model".to_string(),
            None => "too few paired tracks to tell".to_string(),
            Some(v) if v.n_tracks < MIN_TRACKS => format!("too few tracks to tell (under {MIN_TRACKS})"),
            Some(v) if v.worse() == Some(false) => {
                format!("best, ahead of {} by {:.2} m", v.reference, -v.difference.0)
            }
            Some(v) => format!("no difference shown from {}", v.reference),
        }
    }

    /// The one-line standing.
    pub fn line(&self) -> String {
        let ranking: Vec<String> = self.ranking.iter().map(|(m, a)| format!("{m} {a:.2}")).collect();
        let difference = self.best_vs_next.as_ref().map_or(String::new(), |v| {
            let seeds = if v.seed_difference.is_some() { format!(", {}", v.seed_text()) } else { String::new() };
            format!("; best - next {} m over {} tracks{seeds}", v.difference_text(), v.n_tracks)
        });
        format!(
            "{} ({}), ADE at {} s: {}: {}{} (ranking: {})",
            self.test_set,
            self.setting,
            self.horizon_s,
            self.best(),
            self.answer(),
            difference,
            ranking.join(", ")
        )
    }
}

/// One [`Standing`] per test set and setting with at least one scored model, in cell order.
pub fn standings(cells: &[CellResult], bootstrap: usize, seed: u64) -> Vec<Standing> {
    // Seeded apart from the verdicts, so adding a model to a sweep leaves their intervals alone.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7374_616e);
    let mut groups: Vec<([String; 5], Vec<&CellResult>)> = Vec::new();
    for c in cells {
        let x = &c.cell;
        let key = [&x.test_set, &x.handedness, &x.frame_rate, &x.channels, &x.inputs].map(String::clone);
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, cells)) => cells.push(c),
            None => groups.push((key, vec![c])),
        }
    }
    let mut out = Vec::new();
    for ([test_set, handedness, rate, channels, inputs], cells) in groups {
        // The longest horizon every model of the setting reached.
        let Some(h) = (0..cells[0].horizons.len())
            .rev()
            .find(|&i| cells.iter().all(|c| shared_horizons(cells[0], c).contains(&i)))
        else {
            continue;
        };
        let mut ranked: Vec<&CellResult> = cells;
        ranked.sort_by(|a, b| a.horizons[h].ade.total_cmp(&b.horizons[h].ade));
        let best_vs_next = ranked.get(1).and_then(|next| {
            let (best, next_name) = (ranked[0], next.cell.model.clone());
            let context = format!("{test_set} ({handedness}, {rate}, {channels} channels, {inputs})");
            let model = best.cell.model.clone();
            paired(Question::Models, &model, context, next, best, next_name, model.clone(), h, bootstrap, &mut rng)
        });
        out.push(Standing {
            setting: format!("{handedness}, {rate}, {channels} channels, {inputs}"),
            test_set,
            horizon_s: ranked[0].horizons[h].horizon_s,
            ranking: ranked.iter().map(|c| (c.cell.model.clone(), c.horizons[h].ade)).collect(),
            best_vs_next,
        });
    }
    out
}

/// The indices of the horizons both cells scored tracks at.
fn shared_horizons(a: &CellResult, b: &CellResult) -> Vec<usize> {
    a.horizons
        .iter()
        .zip(&b.horizons)
        .enumerate()
        .filter(|(_, (x, y))| x.n > 0 && y.n > 0 && x.horizon_s == y.horizon_s)
        .map(|(i, _)| i)
        .collect()
}

/// The paired comparison of `b` against `a` at horizon index `h`, over the vehicles both
/// scored (matched by sequence and track id, starting within a frame).
#[allow(clippy::too_many_arguments)]
fn paired(
    question: Question,
    model: &str,
    context: String,
    a: &CellResult,
    b: &CellResult,
    reference: String,
    compared: String,
    h: usize,
    bootstrap: usize,
    rng: &mut ChaCha8Rng,
) -> Option<Verdict> {
    let mut by_vehicle: BTreeMap<(&str, u32), Vec<&CellTrack>> = BTreeMap::new();
    for t in &b.tracks {
        by_vehicle.entry((t.sequence.as_str(), t.vehicle)).or_default().push(t);
    }
    let mut pairs = Vec::new();
    let mut sequences = Vec::new();
    for t in &a.tracks {
        let Some(candidates) = by_vehicle.get(&(t.sequence.as_str(), t.vehicle)) else { continue };
        // The same run: the nearest start, within a 5 Hz frame.
        let best =
            candidates.iter().min_by(|x, y| (x.start_s - t.start_s).abs().total_cmp(&(y.start_s - t.start_s).abs()));
        if let Some(u) = best.filter(|u| (u.start_s - t.start_s).abs() <= 0.2 + 1e-9)
            && let (Some(Some(x)), Some(Some(y))) = (t.ade_m.get(h), u.ade_m.get(h))
        {
            pairs.push((*x, *y));
            sequences.push(t.sequence.as_str());
        }
    }
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let diffs: Vec<f64> = pairs.iter().map(|(x, y)| y - x).collect();
    // Resampling the tracks' sequences where there are several: tracks of one drive share it.
    let (e, _) = bootstrap_paired(&diffs, &sequences, bootstrap, rng);
    // A baseline or a single network is one fixed value: its ADE, no spread of its own.
    let seeds = |c: &CellResult| {
        let x = &c.horizons[h];
        if x.seeds.is_empty() { vec![x.ade] } else { x.seeds.clone() }
    };
    let (sa, sb) = (seeds(a), seeds(b));
    Some(Verdict {
        seed_difference: welch(&sa, &sb),
        seeds: (sa.len().max(1), sb.len().max(1)),
        question,
        model: model.to_string(),
        context,
        reference,
        compared,
        horizon_s: a.horizons[h].horizon_s,
        n_tracks: pairs.len(),
        ade: (pairs.iter().map(|p| p.0).sum::<f64>() / n, pairs.iter().map(|p| p.1).sum::<f64>() / n),
        difference: (e.mean, e.ci_low, e.ci_high),
    })
}

/// `b`'s mean minus `a`'s with its 95% Welch interval, each a model's seeds' own ADEs (one
/// value: a fixed model, no variance of its own); `None` unless one has two seeds or more.
fn welch(a: &[f64], b: &[f64]) -> Option<(f64, f64, f64)> {
    let moments = |x: &[f64]| {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = if x.len() > 1 { x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        (mean, var / n, x.len())
    };
    if a.is_empty() || b.is_empty() || (a.len() < 2 && b.len() < 2) {
        return None;
    }
    let ((ma, va, na), (mb, vb, nb)) = (moments(a), moments(b));
    let se2 = va + vb;
    let d = mb - ma;
    if se2 <= 0.0 {
        return Some((d, d, d));
    }
    // Welch-Satterthwaite degrees of freedom, over the models that have several seeds.
    let part = |v: f64, n: usize| if n > 1 { v * v / (n as f64 - 1.0) } else { 0.0 };
    let df = se2 * se2 / (part(va, na) + part(vb, nb));
    let half = t975(df) * se2.sqrt();
    Some((d, d - half, d + half))
}

/// The 97.5% quantile of Student's t at `df` degrees of freedom, rounded down to a whole
/// number of them (so the interval errs wide).
fn t975(df: f64) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    let k = df.floor().max(1.0) as usize;
    match k {
        1..=30 => T[k - 1],
        31..=60 => 2.042,
        61..=120 => 2.000,
        _ => 1.980,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cells::{Cell, CellHorizon};

    /// A cell of model `m` on `kitti` whose track `i` (of 20) has ADE `ade(i)` at 1 and 2 s.
    fn cell(handedness: &str, rate: &str, channels: &str, start_s: f64, ade: impl Fn(u32) -> f64) -> CellResult {
        let tracks: Vec<CellTrack> = (0..20)
            .map(|i| CellTrack {
                sequence: format!("{:04}", i % 4),
                vehicle: i,
                start_s,
                ade_m: vec![Some(ade(i) / 2.0), Some(ade(i))],
            })
            .collect();
        let mean = tracks.iter().map(|t| t.ade_m[1].unwrap()).sum::<f64>() / 20.0;
        CellResult {
            cell: Cell {
                model: "m".into(),
                model_domain: "rht".into(),
                test_set: "kitti".into(),
                handedness: handedness.into(),
                frame_rate: rate.into(),
                channels: channels.into(),
                inputs: "labels".into(),
                seed: None,
                request: crate::testing::cv_request(),
                key: format!("{handedness}{rate}{channels}"),
            },
            cached: false,
            horizons: [1.0, 2.0]
                .map(|h| CellHorizon { horizon_s: h, n: 20, ade: mean * h / 2.0, ci: (0.0, 9.0), seeds: vec![] })
                .to_vec(),
            step_errors: (0.1, vec![]),
            tracks,
            step_curve: Default::default(),
        }
    }

    /// The cells a sweep's results would hold (what the verdicts read).
    fn results(cells: Vec<CellResult>) -> Vec<CellResult> {
        cells
    }

    #[test]
    fn a_consistent_gap_fails_transfer_and_noise_around_zero_holds() {
        let base = |i: u32| 1.0 + 0.1 * i as f64;
        // Every vehicle 0.2 m worse when mirrored: a clear failure.
        let worse =
            results(vec![cell("rht", "10hz", "all", 3.0, base), cell("lht", "10hz", "all", 3.0, |i| base(i) + 0.2)]);
        let v = verdicts(&worse, 500, 0);
        assert_eq!(v.len(), 1);
        assert_eq!((v[0].question, v[0].n_tracks, v[0].horizon_s), (Question::Handedness, 20, 2.0));
        assert!((v[0].difference.0 - 0.2).abs() < 1e-9 && v[0].difference.1 > 0.0, "{:?}", v[0]);
        assert_eq!(v[0].worse(), Some(true));
        assert!(v[0].line().contains("rht to lht transfer on kitti") && v[0].line().contains("fails: lht is worse"));
        // Half the vehicles better, half worse by the same amount: no difference shown.
        let mixed = |i: u32| base(i) + if i.is_multiple_of(2) { 0.3 } else { -0.3 };
        let v = verdicts(
            &results(vec![cell("rht", "10hz", "all", 3.0, base), cell("lht", "10hz", "all", 3.0, mixed)]),
            500,
            0,
        );
        assert_eq!(v[0].worse(), None);
        assert!(v[0].line().contains("holds (no difference shown)"), "{}", v[0].line());
    }

    #[test]
    fn compare_entries_pair_two_models_on_each_shared_setting_and_horizon() {
        let named = |model: &str, handedness: &str, ade: fn(u32) -> f64| {
            let mut c = cell(handedness, "10hz", "all", 3.0, ade);
            c.cell.model = model.into();
            c
        };
        let r = results(vec![
            named("cv", "rht", |i| 2.0 + 0.1 * i as f64),
            named("net", "rht", |i| 1.5 + 0.1 * i as f64),
            named("net", "lht", |i| 1.5 + 0.1 * i as f64),
        ]);
        let entry = Comparison { model: "net".into(), against: "cv".into() };
        let v = comparisons(&r, std::slice::from_ref(&entry), 200, 0).unwrap();
        assert_eq!(v.len(), 2, "both horizons of the one setting cv was scored on");
        assert_eq!(v.iter().map(|v| v.horizon_s).collect::<Vec<_>>(), [1.0, 2.0]);
        assert!(v.iter().all(|v| v.question == Question::Models && v.worse() == Some(false) && v.n_tracks == 20));
        assert!((v[1].difference.0 + 0.5).abs() < 1e-9, "{:?}", v[1]);
        assert!(
            v[1].line().starts_with("net, against cv on kitti (rht, 10hz, all channels, labels): better by 0.50 m"),
            "{}",
            v[1].line()
        );
        assert!(verdicts(&r, 200, 0).iter().all(|v| v.question != Question::Models), "only where asked");
        let typo = Comparison { model: "nett".into(), against: "cv".into() };
        let e = comparisons(&r, &[entry, typo], 200, 0).unwrap_err().to_string();
        assert!(e.contains("`compare` 2: \"nett\" is not a model of the sweep"), "{e}");
    }

    #[test]
    fn a_difference_within_the_seeds_spread_is_not_called_real() {
        // Every vehicle 0.1 m worse on the seed average, so clear over tracks.
        let with_seeds = |channels: &str, offset: f64, seeds: [f64; 3]| {
            let mut c = cell("rht", "10hz", channels, 3.0, move |i| 1.0 + 0.1 * i as f64 + offset);
            c.horizons[1].seeds = seeds.to_vec();
            c
        };
        let mean = |x: [f64; 3]| x.iter().sum::<f64>() / 3.0;
        let all = [1.85, 1.95, 2.05];
        // Seeds spread 0.2 m: a 0.1 m difference is run-to-run variation.
        let wide = [1.85, 2.05, 2.25];
        let r = results(vec![with_seeds("all", 0.0, all), with_seeds("no-road", 0.1, wide)]);
        let v = verdicts(&r, 300, 0);
        let v = v.iter().find(|v| v.question == Question::Channel).unwrap();
        assert!(v.difference.1 > 0.0, "clear over tracks: {v:?}");
        let (d, lo, hi) = v.seed_difference.unwrap();
        assert!((d - (mean(wide) - mean(all))).abs() < 1e-9 && lo < 0.0 && hi > 0.0, "{v:?}");
        // The Welch interval by hand: se^2 = 0.01/3 + 0.04/3 on 2.94 degrees of freedom, rounded
        // down to 2: t = 4.303.
        let half = 4.303 * (0.05_f64 / 3.0).sqrt();
        assert!((hi - d - half).abs() < 1e-9, "{hi} {d} {half}");
        assert_eq!(v.worse(), None);
        assert!(
            v.line().contains("not distinguishable from zero") && v.line().ends_with("m over 3 / 3 seeds"),
            "{}",
            v.line()
        );
        // Seeds within 0.02 m of each other: the 0.1 m is real.
        let tight = |x: f64| [x - 0.01, x, x + 0.01];
        let r = results(vec![with_seeds("all", 0.0, tight(1.95)), with_seeds("no-road", 0.1, tight(2.05))]);
        let v = verdicts(&r, 300, 0);
        let v = v.iter().find(|v| v.question == Question::Channel).unwrap();
        assert_eq!(v.worse(), Some(true), "{v:?}");
        // A baseline against one network: no seeds to speak of, the tracks decide; against
        // three seeds, only theirs vary.
        assert_eq!(welch(&[1.0], &[2.0]), None);
        let (d, lo, hi) = welch(&[1.0], &[1.9, 2.0, 2.1]).unwrap();
        assert!((d - 1.0).abs() < 1e-12 && (hi - d - 4.303 * (0.01_f64 / 3.0).sqrt()).abs() < 1e-9, "{lo} {hi}");
    }

    #[test]
    fn the_standing_names_the_best_model_and_whether_its_lead_is_clear() {
        let named = |model: &str, ade: fn(u32) -> f64| {
            let mut c = cell("rht", "10hz", "all", 3.0, ade);
            c.cell.model = model.into();
            c
        };
        // The network ahead of cv on every vehicle, frozen far behind: a clear lead.
        let r = results(vec![
            named("frozen", |i| 9.0 + 0.1 * i as f64),
            named("cv", |i| 2.0 + 0.1 * i as f64),
            named("net", |i| 1.7 + 0.1 * i as f64),
        ]);
        let s = standings(&r, 300, 0);
        assert_eq!(s.len(), 1);
        assert_eq!((s[0].best(), s[0].horizon_s), ("net", 2.0));
        let order: Vec<&str> = s[0].ranking.iter().map(|(m, _)| m.as_str()).collect();
        assert_eq!(order, ["net", "cv", "frozen"]);
        let v = s[0].best_vs_next.as_ref().unwrap();
        assert_eq!((v.reference.as_str(), v.compared.as_str(), v.n_tracks), ("cv", "net", 20));
        assert!((v.difference.0 + 0.3).abs() < 1e-9, "{v:?}");
        assert!(
            s[0].line()
                .starts_with("kitti (rht, 10hz, all channels, labels), ADE at 2 s: net: best, ahead of cv by 0.30 m"),
            "{}",
            s[0].line()
        );
        // Ahead on average but on only half the vehicles: not a clear lead.
        let r = results(vec![
            named("cv", |i| 2.0 + 0.1 * i as f64),
            named("net", |i| 1.9 + 0.1 * i as f64 + if i.is_multiple_of(2) { 0.6 } else { -0.6 }),
        ]);
        let s = standings(&r, 300, 0);
        assert_eq!(s[0].best(), "net");
        assert!(s[0].answer().starts_with("no difference shown from cv"), "{}", s[0].answer());
        // Each setting has its own standing: the mirrored cells rank apart.
        let mut mirrored = named("cv", |i| 2.0 + 0.1 * i as f64);
        mirrored.cell.handedness = "lht".into();
        let r = results(vec![named("cv", |i| 2.0 + 0.1 * i as f64), mirrored]);
        let s = standings(&r, 100, 0);
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].answer(), "the only model");
    }

    #[test]
    fn rates_pair_the_same_runs_and_channels_say_their_worth() {
        let base = |i: u32| 1.0 + 0.1 * i as f64;
        let r = results(vec![
            cell("rht", "10hz", "all", 3.0, base),
            // The same runs at 5 Hz start within a frame of their 10 Hz start.
            cell("rht", "5hz", "all", 3.1, |i| base(i) + 0.1),
            cell("rht", "10hz", "no-road", 3.0, |i| base(i) + 0.5),
        ]);
        let v = verdicts(&r, 500, 0);
        let rate = v.iter().find(|v| v.question == Question::FrameRate).unwrap();
        assert_eq!((rate.reference.as_str(), rate.compared.as_str(), rate.n_tracks), ("10hz", "5hz", 20));
        assert!(rate.line().contains("worse at 5hz"), "{}", rate.line());
        let channel = v.iter().find(|v| v.question == Question::Channel).unwrap();
        assert!(
            channel.line().contains("no-road against all") && channel.line().contains("worth 0.50 m"),
            "{}",
            channel.line()
        );
        // Two tracks are no evidence either way.
        let mut few =
            results(vec![cell("rht", "10hz", "all", 3.0, base), cell("lht", "10hz", "all", 3.0, |i| base(i) + 1.0)]);
        few.iter_mut().for_each(|c| c.tracks.truncate(2));
        let v = verdicts(&few, 100, 0);
        assert_eq!((v[0].n_tracks, v[0].worse()), (2, None));
        assert!(v[0].line().contains("too few tracks to tell"), "{}", v[0].line());
        // A model whose domain names its rate and handedness is compared from them.
        let mut own = results(vec![
            cell("lht", "5hz", "all", 3.1, |i| base(i) + 0.1),
            cell("lht", "10hz", "all", 3.0, base),
            cell("rht", "10hz", "all", 3.0, |i| base(i) + 0.2),
        ]);
        own.iter_mut().for_each(|c| c.cell.model_domain = "lht 10hz".into());
        let v = verdicts(&own, 200, 0);
        let subjects: Vec<String> = v.iter().map(|v| v.subject()).collect();
        assert_eq!(subjects, ["lht to rht transfer", "10hz to 5hz"], "{v:?}");
        assert!(v[0].line().contains("fails: rht is worse"), "{}", v[0].line());
        // Runs that start far apart are different runs: nothing to pair.
        let apart = results(vec![cell("rht", "10hz", "all", 3.0, base), cell("rht", "5hz", "all", 9.0, base)]);
        assert!(verdicts(&apart, 100, 0).is_empty());
    }
}

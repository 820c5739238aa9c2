//! `infer demo`: the main job on the KITTI folder.

use std::path::PathBuf;

use clap::{Args, Parser};

use super::eval::{EvalArgs, PredictorName, ProtocolArg, score};
use super::{KittiArgs, write_atomic};

#[derive(Args, Debug)]
pub struct DemoArgs {
    #[command(flatten)]
    kitti: KittiArgs,
    /// Output folder (summary, PNG renderings, one JSON + Markdown report per run, and
    /// `baselines.md` with every table).
    #[arg(long, value_name = "DIR", default_value = "out/demo")]
    out: PathBuf,
    /// Bootstrap resamples for the intervals.
    #[arg(long, default_value_t = 1000)]
    bootstrap: usize,
}

pub fn run(args: DemoArgs) -> anyhow::Result<i32> {
    let data = args.kitti.load()?;
    let summary = super::data::summary_table(&data);
    print!("{summary}");
    write_atomic(&args.out.join("summary.txt"), &summary)?;

    // A few grids to look at: the middle frame of the first three scenes with a map, with a
    // vehicle of that frame as VoI, and the same frame mirrored (left-hand traffic).
    let renders = args.out.join("renders");
    std::fs::create_dir_all(&renders)?;
    let raster = infer_sim::Rasterizer::new(infer_sim::GridSpec::PAPER);
    for scene in data.scenes.iter().filter(|s| !s.map.is_empty()).take(3) {
        let f = scene.frames.len() / 2;
        let voi = scene.frames[f].agents.iter().find(|a| a.class.is_vehicle()).map(|a| a.id);
        for (s, tag) in [(scene.clone(), ""), (scene.mirrored(), "_mirrored")] {
            let g = raster.render(&s, f, voi);
            let p = renders.join(format!("{}_{f:04}{tag}.png", s.provenance.sequence));
            infer_sim::render::save_png(&infer_sim::render::to_rgb(&g), &p)?;
        }
    }

    // The defaults of `infer eval`, taken from its own argument definitions.
    #[derive(Parser)]
    struct Defaults {
        #[command(flatten)]
        eval: EvalArgs,
    }
    let base = Defaults::parse_from(["eval"]).eval;
    let scenes = data.scenes;
    let mut all = String::from("# Baselines on the KITTI folder\n\n");
    for protocol in [ProtocolArg::Paper, ProtocolArg::Strict] {
        for predictor in [PredictorName::Cv, PredictorName::Ctrv, PredictorName::Markov] {
            let run =
                EvalArgs { predictor, protocol, bootstrap: args.bootstrap, kitti: args.kitti.clone(), ..base.clone() };
            let report = score(&run, &scenes, super::eval::build_predictor(&run)?.as_ref())?;
            print!("\n{}", report.to_table());
            let stem = format!("{}_{}", report.predictor, report.protocol.name());
            write_atomic(&args.out.join(format!("{stem}.json")), &report.to_json())?;
            write_atomic(&args.out.join(format!("{stem}.md")), &report.to_markdown())?;
            all += &report.to_markdown();
            all.push('\n');
        }
    }
    write_atomic(&args.out.join("baselines.md"), &all)?;
    println!("\nreport: {}", args.out.join("baselines.md").display());
    Ok(0)
}

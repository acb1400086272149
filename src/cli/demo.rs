//! `ssgrasp demo`: the whole loop at a small scale on the embedded defaults — a scene capture
//! with a rerun recording, self-supervised collection, training the CPU PointNet preset, and a
//! short clutter trial against the no-learning baseline.

use super::collect::print_progress;
use super::scene::SceneArgs;
use super::train::train;
use super::trial::print_attempt;
use crate::jobs::{CollectJob, TrialJob, DATASET};
use crate::learn::job::TrainJob;
use crate::learn::Arch;
use crate::outputs::{remove_own, OutLock};
use crate::trial::protocol::Mode;
use crate::trial::results::results_markdown;
use crate::viz::Recorder;
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `ssgrasp demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output directory (scene/, dataset/, model/, trial_*/ and demo.rrd inside).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Samples to collect.
    #[arg(long, default_value_t = 3000)]
    pub samples: u64,
    /// Training epochs.
    #[arg(long, default_value_t = 4)]
    pub epochs: usize,
    /// Clutter rounds per planner.
    #[arg(long, default_value_t = 2)]
    pub rounds: usize,
    /// Seed of everything.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// No rerun recording.
    #[arg(long)]
    pub no_rerun: bool,
    /// Settings for the collection and trial steps (`--config FILE`, `--set key=value`).
    #[command(flatten)]
    pub settings: super::settings::SettingsArgs,
}

/// Runs `ssgrasp demo`.
pub fn run(a: &DemoArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let settings = a.settings.load()?;
    let no_rec = Recorder::disabled();
    eprintln!("\n== scene: 12 views of the pile, seed {}", a.seed);
    super::scene::run(&SceneArgs {
        scene: "pile".into(),
        seed: Some(a.seed),
        views: 12,
        out: a.out.join("scene"),
        rerun: (!a.no_rerun && cfg!(feature = "rerun")).then(|| a.out.join("demo.rrd")),
        noise: false,
        overwrite: true,
        robot: "sim".into(),
    })?;
    let _lock = OutLock::acquire(&a.out, "demo")?;
    // The demo starts its dataset afresh: its own earlier files go, nothing else.
    let dataset = a.out.join("dataset");
    remove_own(&dataset, &DATASET)?;
    eprintln!(
        "\n== collect: {} samples, 10 views an arrangement",
        a.samples
    );
    CollectJob {
        scene: "pile".into(),
        samples: a.samples,
        seed: a.seed,
        views: 10,
        pushes: 3,
        shard: (0, 1),
        resume: false,
        truth_labels: false,
        robot: "sim".into(),
        settings: settings.clone(),
    }
    .run(&dataset, &no_rec, &mut print_progress(Instant::now()))?;
    let model = a.out.join("model/pointnet.bpk");
    eprintln!("\n== train: PointNet, CPU preset, {} epochs", a.epochs);
    let job = TrainJob::cpu(dataset, Arch::PointNet, model.clone(), a.epochs, a.seed);
    train(&job, true)?;
    // The same clutter protocol for the learned planner and the no-learning baseline.
    let mut tables = vec![];
    for (model, dir) in [(Some(model), "trial_pointnet"), (None, "trial_geometric")] {
        eprintln!("\n== trial: clutter, {} rounds, into {dir}", a.rounds);
        let job = TrialJob {
            mode: Mode::Clutter,
            rounds: a.rounds,
            seed: a.seed,
            scene: None,
            model,
            robot: "sim".into(),
            settings: settings.clone(),
        };
        let results = job.run(&a.out.join(dir), &no_rec, &mut print_attempt)?;
        tables.push(results_markdown(&results));
    }
    println!(
        "\n== ssgrasp demo: clutter trials (simulation, unknown objects)\n\n{}\n{}",
        tables[0], tables[1]
    );
    println!(
        "demo finished in {:.0} s; files in {}",
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

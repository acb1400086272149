//! `ssgrasp demo`: the whole loop at a small scale on the embedded defaults — a scene capture
//! with a rerun recording, self-supervised collection, training the CPU PointNet preset, and a
//! short clutter trial against the no-learning baseline.

use clap::{Args, Parser};
use std::path::PathBuf;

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

/// Runs one `ssgrasp` command line (without the program name) in this process, echoing it.
pub(super) fn step(args: &[String]) -> anyhow::Result<()> {
    eprintln!("\n$ ssgrasp {}", args.join(" "));
    let cli = super::Cli::try_parse_from(
        std::iter::once("ssgrasp".to_string()).chain(args.iter().cloned()),
    )?;
    super::run(cli)
}

/// Runs `ssgrasp demo`.
pub fn run(a: &DemoArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let out = |p: &str| a.out.join(p).display().to_string();
    let seed = a.seed.to_string();
    let mut scene = vec![
        "scene".into(),
        "--views".into(),
        "12".into(),
        "--seed".into(),
        seed.clone(),
        "--out".into(),
        out("scene"),
        "--overwrite".into(),
    ];
    if !a.no_rerun && cfg!(feature = "rerun") {
        scene.extend(["--rerun".into(), out("demo.rrd")]);
    }
    step(&scene)?;
    let dataset = a.out.join("dataset");
    if dataset.exists() {
        std::fs::remove_dir_all(&dataset)?;
    }
    step(
        &[
            "collect".into(),
            "--samples".into(),
            a.samples.to_string(),
            "--views".into(),
            "10".into(),
            "--seed".into(),
            seed.clone(),
            "--out".into(),
            out("dataset"),
        ]
        .into_iter()
        .chain(a.settings.to_args())
        .collect::<Vec<_>>(),
    )?;
    step(&[
        "train".into(),
        "--data".into(),
        out("dataset"),
        "--model".into(),
        "pointnet".into(),
        "--preset".into(),
        "cpu".into(),
        "--epochs".into(),
        a.epochs.to_string(),
        "--seed".into(),
        seed.clone(),
        "--out".into(),
        out("model/pointnet.bpk"),
        "--quiet".into(),
    ])?;
    // The same clutter protocol for the learned planner and the no-learning baseline.
    let trial = |model: Option<String>, dir: &str| {
        let mut args: Vec<String> = vec![
            "trial".into(),
            "--mode".into(),
            "clutter".into(),
            "--rounds".into(),
            a.rounds.to_string(),
            "--seed".into(),
            seed.clone(),
            "--out".into(),
            out(dir),
        ];
        if let Some(m) = model {
            args.extend(["--model".into(), m]);
        }
        args.extend(a.settings.to_args());
        step(&args)
    };
    trial(Some(out("model/pointnet.bpk")), "trial_pointnet")?;
    trial(None, "trial_geometric")?;
    let pn = std::fs::read_to_string(a.out.join("trial_pointnet/results.md"))?;
    let geo = std::fs::read_to_string(a.out.join("trial_geometric/results.md"))?;
    println!("\n== ssgrasp demo: clutter trials (simulation, unknown objects)\n\n{pn}\n{geo}");
    println!(
        "demo finished in {:.0} s; files in {}",
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

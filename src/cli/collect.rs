//! `ssgrasp collect`: the self-supervised collection loop into dataset shards. With
//! `--robot FILE.toml` naming a live adapter, the loop runs on that arm
//! ([`crate::collect::live`]) and the operator re-arranges the scene when asked.

use crate::collect::live::{collect_live, LiveConfig};
use crate::collect::records::Progress;
use crate::jobs::{open_dataset_dir, CollectJob, COLLECT_REPORT};
use crate::robot_file::{AdapterKind, RobotConfig};
use crate::sim::cell::load_scene;
use crate::trial::operator::Console;
use crate::viz::Recorder;
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `ssgrasp collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Scene file (or built-in name) for the initial arrangements.
    #[arg(long, default_value = "pile")]
    pub scene: String,
    /// Samples of the whole dataset (all shards together): the run stops at exactly this many;
    /// shard I/N collects ⌊samples / N⌋ (+1 for the first samples mod N shards).
    #[arg(long, default_value_t = 2000)]
    pub samples: u64,
    /// Output dataset directory (shards + manifest.json + collect_report.json).
    #[arg(long, default_value = "out/dataset")]
    pub out: PathBuf,
    /// Seed of everything.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Views per arrangement.
    #[arg(long, default_value_t = 12)]
    pub views: usize,
    /// Pushes per episode before the scene is reset from the file.
    #[arg(long, default_value_t = 3)]
    pub pushes: usize,
    /// This process's part `I/N` of the arrangements (parallel jobs).
    #[arg(long, default_value = "0/1")]
    pub shard: String,
    /// Continue a killed run in --out (with the same arguments).
    #[arg(long)]
    pub resume: bool,
    /// Label on the simulator's true object surfaces instead of the reconstruction (the
    /// paper's perfect-model comparison); crops still come from the single views.
    #[arg(long)]
    pub truth_labels: bool,
    /// Write a rerun recording (.rrd): frames, fused clouds, labelled candidates (green good,
    /// red bad), push arrows; one `arrangement` step each.
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// `sim` (the simulated cell) or a robot file (TOML): with the `sim` adapter its arm (URDF,
    /// camera mount, limits) is simulated; with a `ros2` adapter the loop runs on that arm, --pushes is the number of pushes between two re-arrangements by the operator
    /// (asked on the console, also after a push that changed nothing), and --scene gives only
    /// the table (its centre is where pushes aim).
    #[arg(long, default_value = "sim")]
    pub robot: String,
    /// Reconstruction, labelling (e.g. `--set label.grasps=40`, `--set
    /// label.thresholds.good=0.45`), push and cell settings.
    #[command(flatten)]
    pub settings: super::settings::SettingsArgs,
}

/// Runs `ssgrasp collect`.
pub fn run(a: &CollectArgs) -> anyhow::Result<()> {
    let robot = RobotConfig::from_arg(&a.robot)?;
    if robot.adapter != AdapterKind::Sim {
        return run_live(a, &robot);
    }
    let job = CollectJob {
        scene: a.scene.clone(),
        samples: a.samples,
        seed: a.seed,
        views: a.views,
        pushes: a.pushes,
        shard: parse_shard(&a.shard)?,
        resume: a.resume,
        truth_labels: a.truth_labels,
        robot: a.robot.clone(),
        settings: a.settings.load()?,
    };
    let (_, lib) = load_scene(&job.scene)?;
    super::warn_ungraspable(&lib, job.settings.exec.grip_force, &robot.model()?);
    let rec = match &a.rerun {
        Some(p) => Recorder::to_file(p)?,
        None => Recorder::disabled(),
    };
    let report = job.run(&a.out, &rec, &mut print_progress(Instant::now()))?;
    rec.finish()?;
    eprintln!(
        "{} of {} samples in {} ({} arrangements, {} this run; pushes {}/{} changed)",
        report.samples,
        report.target_samples,
        a.out.display(),
        report.arrangements,
        report.arrangements_this_run,
        report.pushes_changed,
        report.pushes_changed + report.pushes_unchanged
    );
    Ok(())
}

/// Prints a progress line per arrangement: samples, arrangements, pushes, rate and ETA.
pub(super) fn print_progress(t0: Instant) -> impl FnMut(&Progress) {
    move |p: &Progress| {
        let rate = p.samples_this_run as f64 / t0.elapsed().as_secs_f64().max(1e-9);
        let eta = (p.target.saturating_sub(p.samples)) as f64 / rate.max(1e-9);
        eprintln!(
            "[{:>6}/{} samples] arrangements {} pushes {}/{} changed, {:.0} samples/min, ETA {:.0} s",
            p.samples,
            p.target,
            p.arrangements,
            p.pushes_changed,
            p.pushes,
            rate * 60.0,
            eta
        );
    }
}

fn parse_shard(s: &str) -> anyhow::Result<(u64, u64)> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard {s}: expected I/N, e.g. 0/4"))?;
    let (i, n): (u64, u64) = (
        i.trim()
            .parse()
            .with_context(|| format!("--shard {s}: bad I"))?,
        n.trim()
            .parse()
            .with_context(|| format!("--shard {s}: bad N"))?,
    );
    if n == 0 || i >= n {
        anyhow::bail!("--shard {s}: need 0 ≤ I < N");
    }
    Ok((i, n))
}

/// `ssgrasp collect --robot FILE.toml` with a live adapter.
fn run_live(a: &CollectArgs, config: &RobotConfig) -> anyhow::Result<()> {
    if config.adapter == AdapterKind::Replay {
        anyhow::bail!(
            "--robot {}: the replay adapter cannot move the arm; collection needs a live arm \
             (adapter = \"ros2\")",
            a.robot
        );
    }
    if a.shard != "0/1" || a.truth_labels || a.rerun.is_some() {
        anyhow::bail!(
            "--shard, --truth-labels and --rerun apply to the simulated cell only (one real \
             cell, no truth)"
        );
    }
    let _lock = open_dataset_dir(&a.out)?;
    let settings = a.settings.load()?;
    let (spec, _) = load_scene(&a.scene)?;
    let cfg = LiveConfig {
        samples: a.samples,
        seed: a.seed,
        views: a.views,
        sphere: config.view_sphere(),
        rearrange_every: a.pushes,
        recon: settings.recon.clone(),
        label: crate::jobs::labelling_for(&settings.label, &config.model()?)?,
        push: settings.push.clone(),
        workspace_center: spec.table.center,
        max_arrangements: 1000,
        move_timeout: 15.0,
    };
    let mut robot = config.open(None)?;
    let stdin = std::io::stdin();
    let mut console = Console::new(stdin.lock(), std::io::stderr());
    let mut report = collect_live(
        &mut robot,
        &a.out,
        &cfg,
        a.resume,
        &mut console,
        &mut |n, target| eprintln!("[{n:>6}/{target} samples]"),
    )?;
    report.robot = a.robot.clone();
    let path = a.out.join(COLLECT_REPORT);
    crate::error::write_atomic(&path, serde_json::to_string_pretty(&report)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "{} of {} samples in {} ({} arrangements, {} this run; pushes {}/{} changed){}",
        report.samples,
        report.target_samples,
        a.out.display(),
        report.arrangements,
        report.arrangements_this_run,
        report.pushes_changed,
        report.pushes_changed + report.pushes_unchanged,
        if report.quit {
            "; quit by the operator, continue with --resume"
        } else {
            ""
        }
    );
    Ok(())
}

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
    /// This process's part `I/N` of the arrangements (parallel jobs); `auto/N` takes `I` from
    /// a Slurm array task (`SLURM_ARRAY_TASK_ID − SLURM_ARRAY_TASK_MIN`) or a Kubernetes
    /// Indexed Job (`JOB_COMPLETION_INDEX`).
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

/// `--shard I/N`, or `auto/N` with the index from the environment ([`auto_index`]).
fn parse_shard(s: &str) -> anyhow::Result<(u64, u64)> {
    parse_shard_in(s, &|k| std::env::var(k).ok())
}

/// [`parse_shard`] with the environment read through `env` (a variable's value, if set).
fn parse_shard_in(s: &str, env: &dyn Fn(&str) -> Option<String>) -> anyhow::Result<(u64, u64)> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard {s}: expected I/N, e.g. 0/4, or auto/N"))?;
    let n: u64 = n
        .trim()
        .parse()
        .with_context(|| format!("--shard {s}: bad N"))?;
    if n == 0 {
        anyhow::bail!("--shard {s}: need N ≥ 1");
    }
    let i: u64 = if i.trim() == "auto" {
        auto_index(n, env).with_context(|| format!("--shard {s}"))?
    } else {
        i.trim()
            .parse()
            .with_context(|| format!("--shard {s}: bad I"))?
    };
    if i >= n {
        anyhow::bail!("--shard {s}: need 0 ≤ I < N");
    }
    Ok((i, n))
}

/// A Slurm job array's task id (`--array=0-3` → 0…3).
const SLURM_TASK_ID: &str = "SLURM_ARRAY_TASK_ID";
/// The array's first task id (1 for `--array=1-4`).
const SLURM_TASK_MIN: &str = "SLURM_ARRAY_TASK_MIN";
/// The array's number of tasks.
const SLURM_TASK_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
/// A Kubernetes Indexed Job's completion index (0 … completions − 1).
const K8S_INDEX: &str = "JOB_COMPLETION_INDEX";

/// The shard index of this process among `n`, from the cluster's environment (read by `env`):
/// a Slurm array task's `SLURM_ARRAY_TASK_ID − SLURM_ARRAY_TASK_MIN` (so `--array=1-4` gives
/// 0…3; the array must have `n` tasks when `SLURM_ARRAY_TASK_COUNT` says how many), or a
/// Kubernetes Indexed Job's `JOB_COMPLETION_INDEX`. Both set must agree; neither set, an index
/// that is not a number or not below `n` are errors naming the variables and values.
fn auto_index(n: u64, env: &dyn Fn(&str) -> Option<String>) -> anyhow::Result<u64> {
    let number = |var: &str| -> anyhow::Result<Option<u64>> {
        env(var)
            .map(|v| {
                v.trim()
                    .parse::<u64>()
                    .map_err(|_| anyhow::anyhow!("{var}={v:?} is not a non-negative integer"))
            })
            .transpose()
    };
    let slurm = match number(SLURM_TASK_ID)? {
        None => None,
        Some(id) => {
            let min = number(SLURM_TASK_MIN)?.unwrap_or(0);
            if id < min {
                anyhow::bail!("{SLURM_TASK_ID}={id} is below {SLURM_TASK_MIN}={min}");
            }
            if let Some(count) = number(SLURM_TASK_COUNT)?.filter(|&c| c != n) {
                anyhow::bail!(
                    "the Slurm array has {count} task(s) ({SLURM_TASK_COUNT}={count}) but the run \
                     has {n} shards; submit --array=0-{} (one task per shard), or name this \
                     task's shard (--shard I/{n})",
                    n - 1
                );
            }
            let i = id - min;
            if i >= n {
                anyhow::bail!(
                    "{SLURM_TASK_ID}={id} ({SLURM_TASK_MIN}={min}) is shard {i}, not below {n}; \
                     submit --array=0-{} (contiguous, one task per shard)",
                    n - 1
                );
            }
            Some(i)
        }
    };
    let k8s = number(K8S_INDEX)?;
    if let Some(i) = k8s.filter(|&i| i >= n) {
        anyhow::bail!("{K8S_INDEX}={i} is not below {n}; the Indexed Job needs completions: {n}");
    }
    match (slurm, k8s) {
        (Some(a), Some(b)) if a != b => anyhow::bail!(
            "{SLURM_TASK_ID} (shard {a}) and {K8S_INDEX}={b} disagree; unset one of them"
        ),
        (Some(i), _) | (None, Some(i)) => Ok(i),
        (None, None) => anyhow::bail!(
            "auto takes the index from {SLURM_TASK_ID} (a Slurm job array) or {K8S_INDEX} (a \
             Kubernetes Indexed Job), and neither is set; outside those, give it (--shard I/{n})"
        ),
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `parse_shard` over an environment of `vars` only.
    fn shard(s: &str, vars: &[(&str, &str)]) -> anyhow::Result<(u64, u64)> {
        let vars: Vec<(String, String)> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        parse_shard_in(s, &move |k| {
            vars.iter()
                .find(|(name, _)| name == k)
                .map(|(_, v)| v.clone())
        })
    }

    fn err(s: &str, vars: &[(&str, &str)]) -> String {
        format!("{:#}", shard(s, vars).unwrap_err())
    }

    #[test]
    fn explicit_shards_ignore_the_environment() {
        assert_eq!(shard("2/4", &[(SLURM_TASK_ID, "1")]).unwrap(), (2, 4));
        assert_eq!(shard(" 0 / 1 ", &[]).unwrap(), (0, 1));
        for bad in ["4/4", "1/0", "x/4", "1", "-1/4", "auto/0"] {
            assert!(shard(bad, &[]).is_err(), "{bad}");
        }
    }

    #[test]
    fn auto_takes_the_slurm_array_task_or_the_k8s_completion_index() {
        assert_eq!(shard("auto/4", &[(SLURM_TASK_ID, "3")]).unwrap(), (3, 4));
        assert_eq!(shard("auto/4", &[(K8S_INDEX, "0")]).unwrap(), (0, 4));
        // An array of 1-4: the index counts from the array's first task.
        let one_based = [
            (SLURM_TASK_ID, "4"),
            (SLURM_TASK_MIN, "1"),
            (SLURM_TASK_COUNT, "4"),
        ];
        assert_eq!(shard("auto/4", &one_based).unwrap(), (3, 4));
        // Both set and agreeing (a Slurm job inside a pod, say).
        let both = [(SLURM_TASK_ID, "2"), (K8S_INDEX, "2")];
        assert_eq!(shard("auto/4", &both).unwrap(), (2, 4));
    }

    #[test]
    fn auto_errors_name_the_variables_and_values() {
        let e = err("auto/4", &[]);
        assert!(
            e.contains(SLURM_TASK_ID) && e.contains(K8S_INDEX) && e.contains("--shard I/4"),
            "{e}"
        );
        let e = err("auto/4", &[(SLURM_TASK_ID, "4")]);
        assert!(
            e.contains("SLURM_ARRAY_TASK_ID=4") && e.contains("0-3"),
            "{e}"
        );
        let e = err("auto/4", &[(K8S_INDEX, "7")]);
        assert!(
            e.contains("JOB_COMPLETION_INDEX=7") && e.contains("completions: 4"),
            "{e}"
        );
        let e = err("auto/4", &[(K8S_INDEX, "one")]);
        assert!(e.contains("JOB_COMPLETION_INDEX=\"one\""), "{e}");
        let e = err("auto/4", &[(SLURM_TASK_ID, "1"), (K8S_INDEX, "2")]);
        assert!(
            e.contains("disagree") && e.contains("JOB_COMPLETION_INDEX=2"),
            "{e}"
        );
        // A partial array (one task resubmitted) would silently be shard 0: refused.
        let e = err(
            "auto/4",
            &[
                (SLURM_TASK_ID, "2"),
                (SLURM_TASK_MIN, "2"),
                (SLURM_TASK_COUNT, "1"),
            ],
        );
        assert!(
            e.contains("SLURM_ARRAY_TASK_COUNT=1") && e.contains("--shard I/4"),
            "{e}"
        );
        let e = err("auto/4", &[(SLURM_TASK_ID, "0"), (SLURM_TASK_MIN, "1")]);
        assert!(e.contains("below SLURM_ARRAY_TASK_MIN=1"), "{e}");
        assert!(err("auto/4", &[(SLURM_TASK_ID, "")]).contains("SLURM_ARRAY_TASK_ID=\"\""));
    }
}

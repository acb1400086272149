//! `ssgrasp trial`: the paper's grasp experiments in simulation (single target or clutter).
//! With `--robot FILE.toml` naming a live adapter, the same protocols run on that arm behind
//! the safety layer and the operator judges each attempt on the console
//! ([`crate::trial::operator`]).

use crate::jobs::TrialJob;
use crate::robot_file::{AdapterKind, RobotConfig};
use crate::trial::operator::{run_operator_trial, Console, Ended, OperatorConfig};
use crate::trial::protocol::Mode as TrialMode;
use crate::trial::results::{results_markdown, Attempt};
use crate::viz::Recorder;
use anyhow::Context;
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Experiment protocol.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Mode {
    /// Each unknown object alone, `--attempts` per object per set.
    Single,
    /// Six objects piled, up to 10 attempts a round, grasped objects removed.
    Clutter,
    /// VGN's clutter removal: 5 objects a round (scene `vgn_pile` or `vgn_packed`), until
    /// cleared, a ✗ (not an attempt), a clear view or 2 failures in a row (simulation).
    Vgn,
}

/// Arguments of `ssgrasp trial`.
#[derive(Debug, Args)]
pub struct TrialArgs {
    /// Single target or clutter.
    #[arg(long, value_enum, default_value = "clutter")]
    pub mode: Mode,
    /// Trained classifier file (or `geometric`); without it the no-learning geometric baseline
    /// plans.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Scene giving the table and arrangement (default: `single` or `pile` by mode).
    #[arg(long)]
    pub scene: Option<String>,
    /// Sets (single) or rounds (clutter).
    #[arg(long, default_value_t = 1)]
    pub rounds: usize,
    /// Attempts per object per set (single mode; the paper: 4): sets
    /// `protocol.attempts_per_object`.
    #[arg(long)]
    pub attempts: Option<usize>,
    /// Seed of the arrangements and the planner's sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory for results.json and results.md.
    #[arg(long, default_value = "out/trial")]
    pub out: PathBuf,
    /// Write a rerun recording of every attempt (view, candidates, chosen grasp, arm motion,
    /// verdict) to this .rrd file.
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// `sim` (the simulated cell, judged by simulator truth) or a robot file (TOML): with a
    /// `ros2` adapter the attempts run on that arm and the operator judges them on the console;
    /// --scene and --rerun do not apply.
    #[arg(long, default_value = "sim")]
    pub robot: String,
    /// Real arm: where the gripper opens after an attempt, `x,y,z` of the tcp in the robot base
    /// frame (m), reached pointing down (default: at the home pose).
    #[arg(long, value_parser = parse_xyz)]
    pub drop_pose: Option<[f32; 3]>,
    /// Planner, approach, executor, protocol and cell settings.
    #[command(flatten)]
    pub settings: super::settings::SettingsArgs,
}

/// Parses `x,y,z` (metres).
fn parse_xyz(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: expected x,y,z in metres ({e})"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!(
            "{s:?}: expected three finite numbers x,y,z in metres"
        )),
    }
}

impl TrialArgs {
    /// The protocol named by `--mode`.
    fn protocol_mode(&self) -> TrialMode {
        match self.mode {
            Mode::Single => TrialMode::Single,
            Mode::Clutter => TrialMode::Clutter,
            Mode::Vgn => TrialMode::Vgn,
        }
    }

    /// The trial these arguments describe: the file and `--set`s, then `--attempts`, then a
    /// robot file's `[sim]`; the planner is seeded by `--seed`.
    fn job(&self, robot: &RobotConfig) -> anyhow::Result<TrialJob> {
        let mut s = self.settings.load()?;
        if let Some(n) = self.attempts {
            s.protocol.attempts_per_object = n;
        }
        if robot.source.is_some() && robot.adapter == AdapterKind::Sim {
            s.cell = robot.sim_config()?;
        }
        Ok(TrialJob {
            mode: self.protocol_mode(),
            rounds: self.rounds,
            seed: self.seed,
            scene: self.scene.clone(),
            model: self.model.clone(),
            robot: self.robot.clone(),
            settings: s,
        })
    }
}

/// Prints one attempt's verdict on stderr.
pub(super) fn print_attempt(at: &Attempt) {
    eprintln!(
        "round {} attempt {}: {} {}{}{}",
        at.round,
        at.index,
        at.object.as_deref().unwrap_or("-"),
        if at.verdict.success {
            "success"
        } else {
            "fail"
        },
        at.verdict
            .failure
            .map(|f| format!(" ({f:?})"))
            .unwrap_or_default(),
        if at.verdict.detail.is_empty() {
            String::new()
        } else {
            format!(": {}", at.verdict.detail)
        }
    );
}

/// Runs `ssgrasp trial`.
pub fn run(a: &TrialArgs) -> anyhow::Result<()> {
    let robot = RobotConfig::from_arg(&a.robot)?;
    if robot.adapter != AdapterKind::Sim {
        return run_operator(a, &robot);
    }
    if a.drop_pose.is_some() {
        eprintln!("warning: --drop-pose applies to a real arm only; ignored");
    }
    let job = a.job(&robot)?;
    let (_, lib) = crate::sim::cell::load_scene(&job.scene_arg())?;
    super::warn_ungraspable(&lib, job.resolved().exec.grip_force, &robot.model()?);
    let rec = match &a.rerun {
        Some(p) => Recorder::to_file(p)?,
        None => Recorder::disabled(),
    };
    let results = job
        .run(&a.out, &rec, &mut print_attempt)
        .with_context(|| format!("trial into {}", a.out.display()))?;
    rec.finish()?;
    println!("{}", results_markdown(&results));
    Ok(())
}

/// `ssgrasp trial --robot FILE.toml` with a live adapter: the same protocol on that arm behind
/// the safety layer, judged by the operator on the console (stdin), results rewritten in --out
/// after every attempt.
fn run_operator(a: &TrialArgs, config: &RobotConfig) -> anyhow::Result<()> {
    if a.scene.is_some() || a.rerun.is_some() {
        eprintln!("warning: --scene and --rerun apply to the simulated cell only; ignored");
    }
    if matches!(a.mode, Mode::Vgn) {
        anyhow::bail!(
            "--mode vgn with --robot {}: VGN's protocol generates its scenes and runs on the \
             simulated cell only; on a real cell use --mode clutter",
            a.robot
        );
    }
    if config.adapter == AdapterKind::Replay {
        anyhow::bail!(
            "--robot {}: the replay adapter plays a recording and cannot move the arm; a trial \
             needs a live arm (adapter = \"ros2\")",
            a.robot
        );
    }
    let job = a.job(config)?;
    let settings = job.resolved();
    let gripper = config.model()?.gripper();
    let mut planner = super::plan::make_planner(
        &job.planner_name(),
        settings.planner.clone(),
        settings.approach.clone(),
        gripper,
    )?;
    let run = job.trial_run();
    let ocfg = OperatorConfig {
        clutter: matches!(a.mode, Mode::Clutter),
        rounds: a.rounds,
        attempts: match a.mode {
            Mode::Single => run.protocol.attempts_per_object,
            Mode::Clutter | Mode::Vgn => run.protocol.clutter_attempts,
        },
        exec: settings.exec.clone(),
        approach: settings.approach.clone(),
        drop_position: a.drop_pose,
        seed: a.seed,
        invocation: run.invocation.clone(),
        settings: run.settings.clone(),
        ..Default::default()
    };
    let _lock = crate::outputs::OutLock::acquire(&a.out, "trial")?;
    let mut robot = config.open(None)?;
    let stdin = std::io::stdin();
    let mut console = Console::new(stdin.lock(), std::io::stderr());
    let run = run_operator_trial(
        &mut robot,
        planner.as_mut(),
        &gripper,
        &ocfg,
        &mut console,
        Some(&a.out),
    )
    .with_context(|| {
        format!(
            "trial on {} (results so far in {})",
            a.robot,
            a.out.display()
        )
    })?;
    let stats = robot.stats();
    eprintln!(
        "{} ({} commands passed, {} refused by the safety layer); wrote {}",
        match run.ended {
            Ended::Done => "done",
            Ended::Quit => "quit by the operator",
        },
        stats.passed,
        stats.refused,
        a.out.join("results.json").display()
    );
    println!("{}", results_markdown(&run.results));
    Ok(())
}

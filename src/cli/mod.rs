//! Subcommands of the `ssgrasp` binary, one file each.

pub mod accuracy;
pub mod collect;
pub mod demo;
pub mod eval;
pub mod import_bag;
pub mod label;
pub mod merge;
pub mod plan;
pub mod reconstruct;
pub mod scene;
pub mod settings;
pub mod summarise;
pub mod table;
pub mod train;
pub mod trial;

use clap::{Parser, Subcommand};

/// Prints a warning for each object of the scene `scene`'s library that `arm`'s gripper cannot
/// grasp at all (too wide, too heavy for `grip_force`); returns the library's object count.
pub(crate) fn warn_ungraspable(
    lib: &crate::object::ObjectLibrary,
    grip_force: f32,
    arm: &crate::robot::RobotModel,
) -> usize {
    let g = arm.gripper();
    let payload = crate::robot::graspable::arm_payload(arm, &arm.home()).unwrap_or(f32::INFINITY);
    for w in crate::robot::graspable::graspability_warnings(lib, &g, grip_force, payload) {
        eprintln!("warning: {w}");
    }
    lib.len()
}

/// Self-supervised 6-DOF grasp learning in a simulated cell.
#[derive(Debug, Parser)]
#[command(name = "ssgrasp", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The whole loop at a small scale on the embedded defaults (collect, train, clutter trial).
    Demo(demo::DemoArgs),
    /// Build and settle a scene, move the arm through K views and write depth captures.
    Scene(scene::SceneArgs),
    /// Fuse captures (TSDF) into a complete cloud, segment objects, report acc_Match.
    Reconstruct(reconstruct::ReconstructArgs),
    /// acc_Match of a single-view cloud against a complete cloud (the paper's eq. 4).
    Accuracy(accuracy::AccuracyArgs),
    /// Sample grasps on a reconstruction, label them by force closure, write dataset shards.
    Label(label::LabelArgs),
    /// Turn a recorded ROS 2 session (MCAP bag) into a capture directory.
    ImportBag(import_bag::ImportBagArgs),
    /// The self-supervised collection loop: capture, fuse, label, push, repeat until N samples.
    Collect(collect::CollectArgs),
    /// Join the datasets of `collect --shard I/N` processes into one dataset.
    Merge(merge::MergeArgs),
    /// Train a grasp-quality classifier (PointNet, PointNet++, GPD) on dataset shards.
    Train(train::TrainArgs),
    /// Evaluate a trained classifier on dataset shards.
    Eval(eval::EvalArgs),
    /// Plan grasps on one frame of a capture directory; print and write the ranking (JSON).
    Plan(plan::PlanArgs),
    /// Grasp experiments in simulation: single target or clutter, SR / CR / PT.
    Trial(trial::TrialArgs),
    /// One trial's figures over its seeds (mean ± std) from each seed's results.json.
    Summarise(summarise::SummariseArgs),
    /// The comparison table: two datasets × three classifiers + the baseline, same trials.
    Table(table::TableArgs),
    /// Print the resolved settings (defaults, `--config FILE`, `--set key=value`) as TOML.
    Settings(settings::SettingsCmdArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    crate::memory::keep_freed_memory();
    match cli.command {
        Command::Demo(a) => demo::run(&a),
        Command::Scene(a) => scene::run(&a),
        Command::Reconstruct(a) => reconstruct::run(&a),
        Command::Accuracy(a) => accuracy::run(&a),
        Command::Label(a) => label::run(&a),
        Command::Collect(a) => collect::run(&a),
        Command::Summarise(a) => summarise::run(&a),
        Command::Merge(a) => merge::run(&a),
        Command::ImportBag(a) => import_bag::run(&a),
        Command::Train(a) => train::run(&a),
        Command::Eval(a) => eval::run(&a),
        Command::Plan(a) => plan::run(&a),
        Command::Trial(a) => trial::run(&a),
        Command::Table(a) => table::run(&a),
        Command::Settings(a) => settings::run(&a),
    }
}

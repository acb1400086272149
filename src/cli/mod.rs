//! Subcommands of the `ssgrasp` binary, one file each.

pub mod scene;

use clap::{Parser, Subcommand};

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
    /// Build and settle a scene, move the arm through K views and write depth captures.
    Scene(scene::SceneArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Scene(a) => scene::run(&a),
    }
}

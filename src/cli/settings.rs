//! The settings flags every tuning command shares (`--config FILE`, `--set key=value`), and
//! `ssgrasp settings`, which prints the resolved settings as TOML.

use crate::robot_file::RobotConfig;
use crate::settings::{Settings, SettingsSource};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

/// `--config FILE` and `--set key=value`.
#[derive(Clone, Debug, Default, Args)]
pub struct SettingsArgs {
    /// A TOML file of settings (any subset of the sections `approach`, `planner`, `exec`,
    /// `protocol`, `cell`, `recon`, `label`, `push`; `ssgrasp settings` prints them all).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// One setting, `section.key=value` (repeatable; after --config), e.g.
    /// `--set planner.finger_reach=0.02` or `--set approach.open_margin=0.01`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl SettingsArgs {
    /// The resolved settings.
    pub fn load(&self) -> anyhow::Result<Settings> {
        Settings::load(&SettingsSource {
            file: self.config.as_deref(),
            overrides: &self.set,
        })
        .context("resolving the settings")
    }
}

/// Arguments of `ssgrasp settings`.
#[derive(Debug, Args)]
pub struct SettingsCmdArgs {
    /// The settings to resolve.
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// Also print the safety layer's resolved limits for this robot (`sim` or a robot file),
    /// the envelope its `[safety]` may only tighten.
    #[arg(long, value_name = "sim|FILE.toml")]
    pub robot: Option<String>,
}

/// Runs `ssgrasp settings`.
pub fn run(a: &SettingsCmdArgs) -> anyhow::Result<()> {
    print!("{}", a.settings.load()?.to_toml());
    if let Some(arg) = &a.robot {
        let robot = RobotConfig::from_arg(arg)?;
        let model = robot.model()?;
        let limits = robot.safety_limits(&model)?;
        let text = toml::to_string(&limits).context("printing the safety limits")?;
        println!("\n# The safety layer's limits for --robot {arg} (not a settings section).");
        print!("[robot_safety]\n{text}");
        let g = toml::to_string(&model.gripper()).context("printing the gripper")?;
        let t = model.t_hand_tcp().translation.vector;
        let home = model.home();
        println!(
            "\n# The gripper measured from the URDF ({}), in metres, and where the grasp frame \
             sits in the hand frame (not a settings section).",
            model.source()
        );
        print!(
            "[robot_gripper]\n{g}tcp_offset = [{:.4}, {:.4}, {:.4}]\nhome = {:?}\n",
            t.x, t.y, t.z, home
        );
        // Straight down over the planner's workspace, 5 cm over the table, on a 2 cm grid.
        let w = a.settings.load()?.planner.workspace;
        let r = crate::robot::reach::top_down_reach(
            &model,
            [w[0][0], w[0][1]],
            [w[1][0], w[1][1]],
            0.05,
            0.02,
        );
        println!(
            "\n# Where the gripper points straight down (tcp 5 cm over the table, any yaw) over \
             the planner's workspace x {:.2}..{:.2}, y {:.2}..{:.2} m, 2 cm grid (not a settings \
             section).",
            w[0][0], w[1][0], w[0][1], w[1][1]
        );
        println!(
            "[robot_reach]\nfraction = {:.3}\nmin_x = {}",
            r.fraction(),
            r.min_x().map_or("nan".to_string(), |x| format!("{x:.2}"))
        );
    }
    Ok(())
}

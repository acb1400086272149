//! The settings flags every tuning command shares (`--config FILE`, `--set key=value`), and
//! `ssgrasp settings`, which prints the resolved settings as TOML.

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
}

/// Runs `ssgrasp settings`.
pub fn run(a: &SettingsCmdArgs) -> anyhow::Result<()> {
    print!("{}", a.settings.load()?.to_toml());
    Ok(())
}

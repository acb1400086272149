//! Every tunable setting of a run in one serialisable struct, with its defaults in one place:
//! loaded from a TOML file (`--config FILE`), changed key by key (`--set key=value`), and
//! written whole into `results.json`, the plan JSON and the dataset manifest, so that an output
//! file alone reproduces its run.

use crate::collect::push::PushConfig;
use crate::error::{Error, Result};
use crate::grasp::pipeline::LabelConfig;
use crate::plan::PlannerConfig;
use crate::recon::pipeline::ReconstructConfig;
use crate::robot::Approach;
use crate::sim::sim_robot::SimRobotConfig;
use crate::trial::executor::ExecConfig;
use crate::trial::protocol::Protocol;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The settings of the planner, the approach, the executor, the trial protocol, the simulated
/// cell and the collection loop (reconstruction, labelling, pushes).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// The path to and from every grasp: what the planner checks and the executor drives.
    pub approach: Approach,
    /// The single-view planner (`plan`, `trial`).
    pub planner: PlannerConfig,
    /// How the executor moves and grips (`trial`).
    pub exec: ExecConfig,
    /// The trial protocols' counts (`trial`).
    pub protocol: Protocol,
    /// The simulated robot: motion, gripper, camera (a robot file's `[sim]` replaces it).
    pub cell: SimRobotConfig,
    /// Multi-view fusion (`collect`).
    pub recon: ReconstructConfig,
    /// Candidates, force closure, labels and crops (`collect`).
    pub label: LabelConfig,
    /// Pushes between arrangements (`collect`).
    pub push: PushConfig,
}

impl Default for Settings {
    /// Each stage's defaults; the collection loop labels 40 grasps an arrangement on up to 6
    /// views each and measures acc_Match on every 2nd pixel (the paper's 200 / 50 / 1 cost
    /// 5–10× the time for the same classifier accuracy).
    fn default() -> Self {
        Settings {
            approach: Approach::default(),
            planner: PlannerConfig::default(),
            exec: ExecConfig::default(),
            protocol: Protocol::default(),
            cell: SimRobotConfig::default(),
            recon: ReconstructConfig {
                single_view_stride: 2,
                ..ReconstructConfig::default()
            },
            label: LabelConfig {
                grasps: 40,
                max_views: 6,
                ..LabelConfig::default()
            },
            push: PushConfig::default(),
        }
    }
}

/// Where settings come from: an optional TOML file and `key=value` overrides, applied in order.
#[derive(Clone, Debug, Default)]
pub struct SettingsSource<'a> {
    /// A TOML file of settings (any subset of the sections; the rest keep their defaults).
    pub file: Option<&'a Path>,
    /// `section.key=value` overrides; values are TOML (`0.01`, `true`, `[0.3, 0.0, 0.2]`),
    /// anything that does not parse as TOML is a string.
    pub overrides: &'a [String],
}

impl Settings {
    /// The settings from `source` over the defaults; errors name the file, the `--set` entry
    /// or the key. Every key starts from [`Settings::default`], so a partial section keeps the
    /// other defaults of this struct (not those of the section's own type).
    pub fn load(source: &SettingsSource) -> Result<Settings> {
        let mut table = toml::Table::try_from(Settings::default()).expect("settings serialise");
        if let Some(p) = source.file {
            let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
            let t: toml::Table =
                toml::from_str(&text).map_err(|e| Error::parse(p, e.to_string()))?;
            merge(&mut table, t);
            // Checked here, so an error names the file rather than a later `--set`.
            Settings::from_table(table.clone()).map_err(|e| Error::parse(p, e))?;
        }
        for entry in source.overrides {
            merge(&mut table, override_table(entry)?);
            Settings::from_table(table.clone())
                .map_err(|e| Error::invalid(format!("--set {entry}"), e))?;
        }
        Settings::from_table(table).map_err(|e| Error::invalid("settings", e))
    }

    fn from_table(t: toml::Table) -> std::result::Result<Settings, String> {
        let s: Settings = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| e.to_string().trim().to_string())?;
        s.approach.check()?;
        s.cell
            .check(&crate::robot::RobotModel::default_arm(), "cell")?;
        Ok(s)
    }

    /// The settings as JSON (for `results.json`, the plan JSON and manifests).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("settings serialise")
    }

    /// The settings as a TOML file that `--config` reads back.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("settings serialise")
    }
}

/// `a.b.c=value` as the nested table `{a: {b: {c: value}}}`.
fn override_table(entry: &str) -> Result<toml::Table> {
    let bad = |m: &str| Error::invalid(format!("--set {entry}"), m.to_string());
    let (key, raw) = entry
        .split_once('=')
        .ok_or_else(|| bad("expected section.key=value"))?;
    let path: Vec<&str> = key.trim().split('.').collect();
    if path.len() < 2 || path.iter().any(|p| p.is_empty()) {
        return Err(bad(
            "the key needs a section, e.g. planner.finger_reach or approach.lift",
        ));
    }
    let raw = raw.trim();
    let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    let mut v = value;
    for p in path.iter().rev() {
        let mut t = toml::Table::new();
        t.insert(p.to_string(), v);
        v = toml::Value::Table(t);
    }
    match v {
        toml::Value::Table(t) => Ok(t),
        _ => unreachable!("built as a table"),
    }
}

/// Merges `over` into `base`, tables key by key, other values replaced.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(sets: &[&str]) -> Result<Settings> {
        let o: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Settings::load(&SettingsSource {
            file: None,
            overrides: &o,
        })
    }

    #[test]
    fn overrides_change_one_key_and_keep_the_defaults() {
        let s = with(&[
            "planner.finger_reach=0.02",
            "approach.lift=0.12",
            "protocol.split=data",
        ])
        .unwrap();
        assert_eq!(s.planner.finger_reach, 0.02);
        assert_eq!(s.approach.lift, 0.12);
        assert_eq!(s.protocol.split, crate::object::Split::Data);
        let d = Settings::default();
        assert_eq!(s.planner.max_valley, d.planner.max_valley);
        assert_eq!(s.approach.pregrasp, d.approach.pregrasp);
        // An integer where a float is expected is that float.
        assert_eq!(with(&["exec.grip_force=15"]).unwrap().exec.grip_force, 15.0);
    }

    #[test]
    fn bad_keys_and_values_are_errors_naming_them() {
        let e = with(&["planner.finger_rech=0.02"]).unwrap_err().to_string();
        assert!(e.contains("finger_rech") && e.contains("--set"), "{e}");
        let e = with(&["planner.samples=lots"]).unwrap_err().to_string();
        assert!(e.contains("planner.samples=lots"), "{e}");
        let e = with(&["lift=0.1"]).unwrap_err().to_string();
        assert!(e.contains("section"), "{e}");
        let e = with(&["approach.lift=-1"]).unwrap_err().to_string();
        assert!(e.contains("approach.lift"), "{e}");
        assert!(with(&["planner.seed"]).is_err());
    }

    #[test]
    fn the_written_toml_reads_back_the_same() {
        let s = with(&["planner.clearance_weight=0.5", "exec.hold=1.5"]).unwrap();
        let dir = std::env::temp_dir().join(format!("ssgrasp_settings_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("settings.toml");
        std::fs::write(&p, s.to_toml()).unwrap();
        let back = Settings::load(&SettingsSource {
            file: Some(&p),
            overrides: &[],
        })
        .unwrap();
        assert_eq!(back.to_json(), s.to_json());
        std::fs::write(&p, "[planner]\nbogus = 1\n").unwrap();
        let e = Settings::load(&SettingsSource {
            file: Some(&p),
            overrides: &[],
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("settings.toml") && e.contains("bogus"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

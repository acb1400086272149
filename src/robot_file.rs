//! Robot files (`--robot sim` or `--robot FILE.toml`): which adapter drives the cell, the URDF,
//! a hand-eye override, the safety limits and the ROS 2 topics. Unknown keys are errors that
//! name the key and the file. See `robots/real_arm.example.toml`.
//!
//! [`open_robot`] turns the `--robot` argument into the adapter behind the safety layer.

use crate::error::{Error, Result};
use crate::hardware::replay::ReplayRobot;
use crate::hardware::safety::{Safe, SafetyConfig, SafetyLimits};
use crate::hardware::topics::Topics;
use crate::hardware::Robot;
use crate::math::{iso_from_rows, Iso3};
use crate::robot::{CameraMount, ModelSpec, RobotModel};
use crate::ros::bag::ImportOptions;
use crate::sim::sim_robot::{SimRobot, SimRobotConfig};
use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which adapter implements the [`crate::hardware::Robot`] trait.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AdapterKind {
    /// The simulated cell (rapier).
    #[default]
    Sim,
    /// A recorded session played back (an MCAP bag): captures only, no motion.
    Replay,
    /// A live arm over ROS 2 (built with the `ros2` cargo feature; see the README's section on
    /// real arms).
    Ros2,
}

/// A hand-eye transform `T_link_cam` (the camera optical frame in `link`, by default the hand):
/// either `matrix` (row-major 4×4) or `translation` + `rotation_xyzw`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandEye {
    /// The link the transform is given in; it must be fixed to the hand (default: the hand).
    pub link: Option<String>,
    /// Row-major 4×4 homogeneous matrix.
    pub matrix: Option<[[f32; 4]; 4]>,
    /// Translation in metres (hand frame).
    pub translation: Option<[f32; 3]>,
    /// Rotation quaternion (x, y, z, w).
    pub rotation_xyzw: Option<[f32; 4]>,
}

impl HandEye {
    /// The transform, or a message naming the field at fault.
    pub fn transform(&self) -> std::result::Result<Iso3, String> {
        match (&self.matrix, &self.translation, &self.rotation_xyzw) {
            (Some(m), None, None) => iso_from_rows(m).map_err(|e| format!("hand_eye.matrix: {e}")),
            (None, Some(t), Some(q)) => {
                if t.iter().chain(q).any(|v| !v.is_finite()) {
                    return Err("hand_eye: translation and rotation_xyzw must be finite".into());
                }
                let quat = Quaternion::new(q[3], q[0], q[1], q[2]);
                let n = quat.norm();
                if (n - 1.0).abs() > 1e-3 {
                    return Err(format!(
                        "hand_eye.rotation_xyzw has norm {n}, expected a unit quaternion"
                    ));
                }
                Ok(Iso3::from_parts(
                    Translation3::new(t[0], t[1], t[2]),
                    UnitQuaternion::from_quaternion(quat),
                ))
            }
            _ => Err("hand_eye: give either `matrix`, or `translation` and `rotation_xyzw`".into()),
        }
    }
}

/// Playback of a recorded session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayConfig {
    /// The bag (`.mcap` file or rosbag2 directory), relative to the robot file.
    pub bag: PathBuf,
    /// Matching tolerance in milliseconds.
    #[serde(default = "default_tolerance_ms")]
    pub tolerance_ms: f64,
}

fn default_tolerance_ms() -> f64 {
    20.0
}

/// A robot file.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The adapter.
    #[serde(default)]
    pub adapter: AdapterKind,
    /// URDF of the arm, relative to the robot file (default: the embedded `ssgrasp_arm.urdf`).
    #[serde(default)]
    pub urdf: Option<PathBuf>,
    /// Hand-eye calibration overriding the URDF's camera mount.
    #[serde(default)]
    pub hand_eye: Option<HandEye>,
    /// Which links and joints of `urdf` are the base, hand, tcp, fingers and camera, and where
    /// its meshes are (`[model]`; without it the URDF must use the default arm's names and
    /// gripper).
    #[serde(default, rename = "model")]
    pub model_spec: Option<ModelSpec>,
    /// Safety limits (left-out values come from the URDF).
    #[serde(default)]
    pub safety: SafetyConfig,
    /// ROS 2 names (live adapter).
    #[serde(default)]
    pub topics: Topics,
    /// Recorded session (replay adapter).
    #[serde(default)]
    pub replay: Option<ReplayConfig>,
    /// Simulated robot settings (sim adapter).
    #[serde(default)]
    pub sim: Option<SimRobotConfig>,
    /// Where the multi-view captures are taken (default: a cap of 0.45 m radius, 35–85°
    /// elevation, seen from the robot's side); an arm with a large hand needs a higher cap.
    #[serde(default)]
    pub views: Option<crate::recon::views::ViewSphere>,
    /// The file it was read from (not in the file).
    #[serde(skip)]
    pub source: Option<PathBuf>,
    /// The robot model, once loaded (meshes are read once per file).
    #[serde(skip)]
    loaded: std::sync::OnceLock<RobotModel>,
}

impl RobotConfig {
    /// `sim` (the default simulated cell) or the path of a robot file.
    pub fn from_arg(arg: &str) -> Result<Self> {
        if arg == "sim" {
            return Ok(RobotConfig::default());
        }
        Self::load(arg)
    }

    /// Reads and checks a robot file; relative paths in it are made relative to its directory.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml_str(&text, path)
    }

    /// Parses robot-file text; `path` names it in errors and anchors relative paths.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let mut c: RobotConfig =
            toml::from_str(text).map_err(|e| Error::parse(path, e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new(""));
        if let Some(u) = &mut c.urdf {
            if u.is_relative() {
                *u = dir.join(&*u);
            }
        }
        if let Some(m) = &mut c.model_spec {
            for p in &mut m.package_paths {
                if p.is_relative() {
                    *p = dir.join(&*p);
                }
            }
        }
        if let Some(r) = &mut c.replay {
            if r.bag.is_relative() {
                r.bag = dir.join(&r.bag);
            }
            if !(r.tolerance_ms.is_finite() && r.tolerance_ms >= 0.0) {
                return Err(Error::parse(
                    path,
                    format!("replay.tolerance_ms = {} must be ≥ 0", r.tolerance_ms),
                ));
            }
        }
        if c.adapter == AdapterKind::Replay && c.replay.is_none() {
            return Err(Error::parse(
                path,
                "adapter = \"replay\" needs a [replay] table with `bag`",
            ));
        }
        c.source = Some(path.to_path_buf());
        if let Some(h) = &c.hand_eye {
            h.transform().map_err(|m| Error::parse(path, m))?;
        }
        if let Some(v) = &c.views {
            v.validate().map_err(|m| Error::parse(path, m))?;
        }
        let model = c.model()?;
        c.safety_limits(&model)?;
        if let Some(sim) = &c.sim {
            sim.check(&model, "sim")
                .map_err(|m| Error::parse(path, m))?;
        }
        let tol = c.topics.joint_tolerance;
        let max_tol = Topics::default().joint_tolerance;
        if !(tol.is_finite() && tol > 0.0 && tol <= max_tol) {
            return Err(Error::parse(
                path,
                format!(
                    "topics.joint_tolerance = {tol} rad must lie in (0, {max_tol}] rad (a robot \
                     file may only tighten limits)"
                ),
            ));
        }
        Ok(c)
    }

    fn err(&self, msg: String) -> Error {
        match &self.source {
            Some(p) => Error::parse(p, msg),
            None => Error::invalid("robot", msg),
        }
    }

    /// The robot model: the file's URDF (named by its `[model]` table), or the embedded default
    /// arm, with the file's `[hand_eye]` as the camera mount. Loaded once per file.
    pub fn model(&self) -> Result<RobotModel> {
        if let Some(m) = self.loaded.get() {
            return Ok(m.clone());
        }
        let mount = self.mount()?;
        let spec = self.model_spec.clone().unwrap_or_default();
        let model = match &self.urdf {
            Some(u) => RobotModel::load_with(u, &spec, mount.as_ref()),
            None if self.model_spec.is_some() => {
                return Err(self.err("a [model] table needs `urdf`, the URDF it names".into()))
            }
            None if mount.is_none() => Ok(RobotModel::default_arm()),
            None => RobotModel::parse(
                crate::robot::DEFAULT_URDF,
                crate::robot::load::DEFAULT_URDF_SOURCE,
                &spec,
                &crate::robot::mesh_link::MeshResolver::default(),
                mount.as_ref(),
            ),
        }
        .map_err(|e| self.err(format!("urdf: {e}")))?;
        if self.model_spec.is_none() {
            // Without a [model] table the default arm's gripper stands for this one.
            model
                .check_gripper(&crate::robot::GripperGeometry::default())
                .map_err(|e| {
                    self.err(format!(
                        "urdf: {e} (a URDF with another gripper needs a [model] table)"
                    ))
                })?;
        }
        Ok(self.loaded.get_or_init(|| model).clone())
    }

    /// The `[hand_eye]` table as a camera mount, if the file has one.
    fn mount(&self) -> Result<Option<CameraMount>> {
        self.hand_eye
            .as_ref()
            .map(|h| {
                Ok(CameraMount {
                    link: h.link.clone(),
                    t_link_cam: h.transform().map_err(|m| self.err(m))?,
                })
            })
            .transpose()
    }

    /// The capture views' cap: the file's `[views]`, else the default.
    pub fn view_sphere(&self) -> crate::recon::views::ViewSphere {
        self.views.clone().unwrap_or_default()
    }

    /// The simulated robot's settings: the file's `[sim]` table, else the defaults, simulating
    /// this file's arm.
    pub fn sim_config(&self) -> Result<SimRobotConfig> {
        self.simulating(self.sim.clone().unwrap_or_default())
    }

    /// The simulated cell of a run whose settings give `cell`: a robot file's [`Self::sim_config`]
    /// (its `[sim]` replaces the cell settings), else `cell` simulating the embedded arm.
    pub fn sim_cell(&self, cell: &SimRobotConfig) -> Result<SimRobotConfig> {
        match &self.source {
            Some(_) => self.sim_config(),
            None => self.simulating(cell.clone()),
        }
    }

    /// `config` set to simulate this file's arm (its URDF and camera mount).
    pub fn simulating(&self, config: SimRobotConfig) -> Result<SimRobotConfig> {
        Ok(SimRobotConfig {
            arm: Some(std::sync::Arc::new(self.model()?)),
            ..config
        })
    }

    /// `inner` behind the safety layer with this file's limits, resolved against [`Self::model`].
    pub fn guard<R: Robot>(&self, inner: R) -> Result<Safe<R>> {
        let model = self.model()?;
        let limits = self.safety_limits(&model)?;
        Ok(Safe::with_limits(inner, model, limits))
    }

    /// Checks that a simulated robot stands for this file (it simulates the file's URDF, as
    /// [`RobotConfig::sim_config`] builds it) and mounts its camera at the file's hand-eye.
    pub fn prepare_sim(&self, sim: &mut SimRobot) -> Result<()> {
        let model = self.model()?;
        if sim.model.source() != model.source() {
            return Err(self.err(format!(
                "the simulated cell was built for {}, not for this file's arm {}",
                sim.model.source(),
                model.source()
            )));
        }
        sim.model = sim.model.clone().with_hand_eye(model.t_hand_cam());
        Ok(())
    }

    /// Opens the file's adapter behind the safety layer. `sim` is the simulated robot of the
    /// built cell, used (and required) when the adapter is `sim`.
    pub fn open(&self, sim: Option<SimRobot>) -> Result<SafeRobot> {
        let inner: Box<dyn Robot> = match self.adapter {
            AdapterKind::Sim => {
                let mut sim = sim.ok_or_else(|| {
                    self.err(
                        "adapter = \"sim\" needs a simulated cell, and this command builds none"
                            .into(),
                    )
                })?;
                self.prepare_sim(&mut sim)?;
                Box::new(sim)
            }
            AdapterKind::Replay => Box::new(self.open_replay()?),
            AdapterKind::Ros2 => return self.open_ros2(),
        };
        self.guard(inner)
    }

    #[cfg(feature = "ros2")]
    fn open_ros2(&self) -> Result<SafeRobot> {
        let model = self.model()?;
        let limits = self.safety_limits(&model)?;
        let live = crate::hardware::ros2::Ros2Robot::connect(&self.topics, model.clone(), &limits)?;
        let hook = live.stop_hook();
        let mut safe = Safe::with_limits(Box::new(live) as Box<dyn Robot>, model, limits);
        safe.set_stop_hook(hook);
        Ok(safe)
    }

    #[cfg(not(feature = "ros2"))]
    fn open_ros2(&self) -> Result<SafeRobot> {
        Err(self.err(
            "adapter = \"ros2\": this ssgrasp was built without the live ROS 2 adapter; rebuild \
             with `cargo build --release --features ros2`"
                .into(),
        ))
    }

    /// The hand-eye override `T_hand_cam`, if the file sets one.
    pub fn t_hand_cam(&self) -> Result<Option<Iso3>> {
        match &self.hand_eye {
            Some(_) => Ok(Some(self.model()?.t_hand_cam())),
            None => Ok(None),
        }
    }

    /// The replay adapter of a file with a `[replay]` table (its bag read and matched).
    pub fn open_replay(&self) -> Result<ReplayRobot> {
        let r = self
            .replay
            .as_ref()
            .ok_or_else(|| self.err("no [replay] table with the bag to play".into()))?;
        let opts = ImportOptions {
            tolerance_s: r.tolerance_ms * 1e-3,
            t_hand_cam: self.t_hand_cam()?,
            ..ImportOptions::default()
        };
        ReplayRobot::open(&r.bag, self.model()?, &opts)
    }

    /// The safety limits for `model`; errors name the file and the `safety.` field.
    pub fn safety_limits(&self, model: &RobotModel) -> Result<SafetyLimits> {
        self.safety
            .resolve(model)
            .map_err(|e| self.err(e.to_string()))
    }
}

/// An adapter opened from `--robot`, behind the safety layer.
pub type SafeRobot = Safe<Box<dyn Robot>>;

/// `--robot sim` (the simulated robot `sim` of the built cell) or `--robot FILE.toml` (the
/// file's adapter), behind the safety layer; errors name the file and the field.
pub fn open_robot(arg: &str, sim: Option<SimRobot>) -> Result<SafeRobot> {
    RobotConfig::from_arg(arg)?.open(sim)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn example_file_parses_and_bad_keys_are_named() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/real_arm.example.toml");
        let c = RobotConfig::load(&p).unwrap();
        assert_eq!(c.adapter, AdapterKind::Ros2);
        assert!(c.t_hand_cam().unwrap().is_some());
        let l = c.safety_limits(&c.model().unwrap()).unwrap();
        assert!(l.velocity[0] < 1.48353);
        let e = RobotConfig::from_toml_str(
            "adapter = \"sim\"\n[safety]\nmax_velocityy = 1\n",
            Path::new("r.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("r.toml") && e.contains("max_velocityy"), "{e}");
        let e =
            RobotConfig::from_toml_str("[safety]\nmax_grip_force = 400.0\n", Path::new("r.toml"))
                .unwrap_err()
                .to_string();
        assert!(
            e.contains("r.toml") && e.contains("safety.max_grip_force"),
            "{e}"
        );
        let e = RobotConfig::from_toml_str("adapter = \"replay\"\n", Path::new("r.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("[replay]"), "{e}");
        let e = RobotConfig::from_toml_str(
            "[hand_eye]\ntranslation = [0, 0, 0]\n",
            Path::new("r.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("rotation_xyzw"), "{e}");
        assert_eq!(
            RobotConfig::from_arg("sim").unwrap().adapter,
            AdapterKind::Sim
        );
    }

    #[test]
    fn hand_eye_reaches_the_model_and_topics_are_checked() {
        let c = RobotConfig::from_toml_str(
            "[hand_eye]\ntranslation = [0.01, 0.02, 0.03]\nrotation_xyzw = [0, 0, 0, 1]\n\
             [topics]\ntrajectory = \"/arm/jt\"\njoint_tolerance = 0.005\n",
            Path::new("r.toml"),
        )
        .unwrap();
        let m = c.model().unwrap();
        assert_eq!(m.t_hand_cam().translation.vector.z, 0.03);
        let q = m.home();
        let want = m.hand_pose(&q).unwrap() * Iso3::translation(0.01, 0.02, 0.03);
        assert!(
            (m.camera_pose(&q).unwrap().translation.vector - want.translation.vector).norm() < 1e-6
        );
        assert_eq!(c.topics.trajectory, "/arm/jt");
        assert_eq!(c.topics.joint_states, "/joint_states");
        let e = RobotConfig::from_toml_str("[topics]\ntrajectori = \"/x\"\n", Path::new("r.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("r.toml") && e.contains("trajectori"), "{e}");
    }

    #[cfg(not(feature = "ros2"))]
    #[test]
    fn ros2_without_the_feature_says_how_to_build_it() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/real_arm.example.toml");
        let e = RobotConfig::load(&p)
            .unwrap()
            .open(None)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("real_arm.example.toml") && e.contains("--features ros2"),
            "{e}"
        );
    }
}

//! Building a whole simulated cell from a scene file: table, arranged objects settled by physics,
//! and the arm, ready to be driven through the [`crate::hardware::Robot`] trait.

use crate::error::{Error, Result};
use crate::hardware::safety::{Safe, SafetyConfig};
use crate::math::Iso3;
use crate::object::{arrange, ObjectLibrary, PlacedObject, SceneSpec};
use crate::robot::RobotModel;
use crate::sim::sim_robot::{SimRobot, SimRobotConfig};
use crate::sim::world::{PhysicsParams, World};
use std::path::{Path, PathBuf};

/// The object library shipped with the binary (`scenes/objects.toml`).
pub const BUILTIN_LIBRARY: &str = include_str!("../../scenes/objects.toml");
/// The scene files shipped with the binary, by name.
pub const BUILTIN_SCENES: [(&str, &str); 3] = [
    ("pile", include_str!("../../scenes/pile.toml")),
    ("packed", include_str!("../../scenes/packed.toml")),
    ("single", include_str!("../../scenes/single.toml")),
];

/// Loads a scene and its library: a file path, or `builtin:NAME` / a bare built-in name
/// (`pile`, `packed`, `single`) for the copies embedded in the binary.
pub fn load_scene(arg: &str) -> Result<(SceneSpec, ObjectLibrary)> {
    let name = arg.strip_prefix("builtin:").unwrap_or(arg);
    let path = Path::new(arg);
    if !path.is_file() {
        if let Some((n, text)) = BUILTIN_SCENES.iter().find(|(n, _)| *n == name) {
            let file = PathBuf::from(format!("scenes/{n}.toml"));
            let spec = SceneSpec::from_toml_str(text, &file)?;
            let lib = ObjectLibrary::from_toml_str(BUILTIN_LIBRARY, "scenes/objects.toml")?;
            spec.check_names(&lib)?;
            return Ok((spec, lib));
        }
    }
    SceneSpec::load_with_library(path)
}

/// What happened while the cell was built.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CellReport {
    /// Seed used for the arrangement.
    pub seed: u64,
    /// Simulated seconds until the objects came to rest.
    pub settle_seconds: f64,
    /// Ids and names of objects that fell off the table while settling (removed from the world).
    pub fell_off: Vec<(u32, String)>,
}

/// A built cell: the simulated robot behind the safety layer, plus what was placed.
pub struct Cell {
    /// The robot and its world, behind the same safety layer as a real arm (in simulated time:
    /// see [`Safe::on_simulated_time`]). Truth and resets go through [`Cell::sim`] and
    /// [`Cell::sim_mut`].
    pub robot: Safe<SimRobot>,
    /// Objects placed by the arrangement (initial poses; fallen ones included).
    pub placed: Vec<PlacedObject>,
    /// The scene it came from.
    pub spec: SceneSpec,
    /// Build report.
    pub report: CellReport,
}

impl Cell {
    /// [`Cell::build`] with default physics and the robot seeded like the arrangement.
    pub fn seeded(
        spec: SceneSpec,
        lib: &ObjectLibrary,
        seed: u64,
        robot: &SimRobotConfig,
    ) -> Result<Cell> {
        let config = SimRobotConfig {
            seed,
            ..robot.clone()
        };
        Cell::build(spec, lib, seed, PhysicsParams::default(), config)
    }

    /// Arranges the scene from `seed`, drops and settles the objects (the arm is added after,
    /// so it never disturbs them) and puts the arm at its home pose.
    pub fn build(
        spec: SceneSpec,
        lib: &ObjectLibrary,
        seed: u64,
        params: PhysicsParams,
        config: SimRobotConfig,
    ) -> Result<Cell> {
        let placed = arrange(&spec, lib, seed)?;
        let mut world = World::new(params);
        let t = &spec.table;
        world.add_table(t.top_z, t.center, t.size, t.thickness, t.friction);
        for p in &placed {
            world.add_object(
                p.id,
                p.name(),
                p.object.shape.shared_shape(),
                &p.pose,
                p.object.mass,
                p.object.friction(),
            )?;
            if p.object.shape.is_mesh() {
                world.set_render_shape(p.id, p.object.shape.render_shape());
            }
        }
        // Still enough that nothing drifts by a voxel (2 mm) while the views are taken.
        let settle_seconds = world.settle_below(5.0, 0.001, 0.02, 0.25);
        let mut fell_off = vec![];
        for p in &placed {
            let pose = world
                .object_pose(p.id)
                .ok_or_else(|| Error::Hardware(format!("object {} vanished", p.id)))?;
            if !spec.table.on_table(&pose) {
                fell_off.push((p.id, p.name().to_string()));
                world.remove_object(p.id);
            }
        }
        let sim = SimRobot::new(world, RobotModel::default_arm(), config)?;
        let robot = behind_safety(sim, &SafetyConfig::default())?;
        Ok(Cell {
            robot,
            placed,
            report: CellReport {
                seed,
                settle_seconds,
                fell_off,
            },
            spec,
        })
    }

    /// The same cell with its safety layer's limits from `safety` (a robot file's `[safety]`),
    /// resolved against the simulated arm's URDF.
    pub fn with_safety(self, safety: &SafetyConfig) -> Result<Cell> {
        let Cell {
            robot,
            placed,
            spec,
            report,
        } = self;
        Ok(Cell {
            robot: behind_safety(robot.into_inner(), safety)?,
            placed,
            spec,
            report,
        })
    }

    /// The simulated robot, read only: simulator truth, its model and gripper.
    pub fn sim(&self) -> &SimRobot {
        self.robot.inner()
    }

    /// The simulated robot itself: calls through it **bypass the safety layer**, for what only
    /// a simulator can do (removing objects, settling, resets).
    pub fn sim_mut(&mut self) -> &mut SimRobot {
        self.robot.inner_mut()
    }

    /// Current true pose of each remaining object.
    pub fn object_poses(&self) -> Vec<(u32, Iso3)> {
        use crate::sim::sim_robot::SimTruth;
        self.sim().object_poses()
    }
}

/// `sim` behind the safety layer with `safety` resolved against its model, on simulated time,
/// with the simulator's IK settings.
pub fn behind_safety(sim: SimRobot, safety: &SafetyConfig) -> Result<Safe<SimRobot>> {
    let model = sim.model.clone();
    let ik = sim.ik.clone();
    let mut safe = Safe::new(sim, model, safety)?.on_simulated_time();
    safe.ik = ik;
    Ok(safe)
}

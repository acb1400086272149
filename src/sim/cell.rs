//! Building a whole simulated cell from a scene file: table, arranged objects settled by physics,
//! and the arm, ready to be driven through the [`crate::hardware::Robot`] trait.

use crate::error::{Error, Result};
use crate::hardware::safety::{Safe, SafetyConfig};
use crate::math::Iso3;
use crate::object::{arrange, Arrangement, ObjectLibrary, PlacedObject, SceneSpec};
use crate::sim::sim_robot::{SimRobot, SimRobotConfig};
use crate::sim::world::{PhysicsParams, World};
use std::path::{Path, PathBuf};

/// The object library shipped with the binary (`scenes/objects.toml`).
pub const BUILTIN_LIBRARY: &str = include_str!("../../scenes/objects.toml");
/// The scene files shipped with the binary, by name.
pub const BUILTIN_SCENES: [(&str, &str); 5] = [
    ("pile", include_str!("../../scenes/pile.toml")),
    ("packed", include_str!("../../scenes/packed.toml")),
    ("single", include_str!("../../scenes/single.toml")),
    ("vgn_pile", include_str!("../../scenes/vgn_pile.toml")),
    ("vgn_packed", include_str!("../../scenes/vgn_packed.toml")),
];

/// Loads a scene and its library: a file path, or `builtin:NAME` / a bare built-in name
/// (`pile`, `packed`, `single`, `vgn_pile`, `vgn_packed`) for the copies embedded in the binary.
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
        let arranged = arrange(&spec, lib, seed)?;
        let mut world = World::new(PhysicsParams {
            finger_torsion: config.finger_torsion,
            ..params
        });
        let t = &spec.table;
        world.add_table(t.top_z, t.center, t.size, t.thickness, t.friction);
        let start = world.time;
        let placed = match &spec.arrangement {
            Arrangement::VgnPile {
                center,
                box_size,
                box_height,
                drop_settle_s,
                ..
            } => {
                let walls = world.add_box_walls(*center, *box_size, *box_height, BOX_WALL);
                for p in &arranged {
                    add(&mut world, p)?;
                    world.settle(*drop_settle_s as f64);
                }
                world.remove_fixed(walls);
                arranged
            }
            Arrangement::VgnPacked { .. } => {
                let want = spec.objects.draw.unwrap_or(spec.objects.names.len());
                let mut kept: Vec<PlacedObject> = Vec::new();
                for p in arranged {
                    if kept.len() == want {
                        break;
                    }
                    if world.overlaps_objects(&p.object.shape.shared_shape(), &p.pose) {
                        continue;
                    }
                    let p = PlacedObject {
                        id: kept.len() as u32 + 1,
                        ..p
                    };
                    add(&mut world, &p)?;
                    world.settle(PACKED_SETTLE_S);
                    kept.push(p);
                }
                kept
            }
            _ => {
                for p in &arranged {
                    add(&mut world, p)?;
                }
                arranged
            }
        };
        // Still enough that nothing drifts by a voxel (2 mm) while the views are taken.
        world.settle_below(5.0, 0.001, 0.02, 0.25);
        let settle_seconds = world.time - start;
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
        let model = config.model();
        let sim = SimRobot::new(world, model, config)?;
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

/// Thickness of the walls of a VGN pile's box (m).
const BOX_WALL: f32 = 0.01;
/// Longest settling after each object of a VGN packed scene (simulated s).
const PACKED_SETTLE_S: f64 = 1.0;

/// Adds a placed object to the world, with its mesh as what the camera sees.
fn add(world: &mut World, p: &PlacedObject) -> Result<()> {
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
    Ok(())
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

//! `ssgrasp scene`: build and settle a scene, move the arm through K views around the workspace
//! and write the depth captures, the camera file and the scene truth. With `--robot FILE.toml`
//! naming a live or replayed adapter, the same views are captured through the [`Robot`] trait
//! (behind the safety layer) and no truth is written.

use crate::camera::capture_io::{write_depth_png, CameraFile, FrameRecord};
use crate::camera::DepthFrame;
use crate::collect::capture::{capture_views, CaptureRun};

use crate::hardware::Robot;
use crate::outputs::{check_out, discard_partial, move_into_place, partial_dir, OutLock, Owned};
use crate::recon::truth_file::{FellOff, ObjectRecord, TableRecord, TruthFile, TRUTH_JSON};
use crate::recon::views::ViewSphere;
use crate::robot_file::{AdapterKind, RobotConfig};
use crate::sim::cell::{load_scene, Cell};
use crate::sim::record::{log_cell, log_frame, log_poses};
use crate::sim::sim_robot::{SimRobot, SimTruth};
use crate::sim::world::PhysicsParams;
use crate::viz::Recorder;
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `ssgrasp scene`.
#[derive(Debug, Args)]
pub struct SceneArgs {
    /// Scene file, or the name of a built-in scene (pile, packed, single).
    #[arg(long, default_value = "pile")]
    pub scene: String,
    /// Arrangement seed (default: the scene file's seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of views to plan on the view sphere (unreachable ones are skipped and counted).
    #[arg(long, default_value_t = 12)]
    pub views: usize,
    /// Output directory (created; must not already hold a capture unless --overwrite).
    #[arg(long, default_value = "out/scene")]
    pub out: PathBuf,
    /// Write a rerun recording to this .rrd file.
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// Depth noise on (D435-like axial noise and dropouts).
    #[arg(long)]
    pub noise: bool,
    /// Replace an existing capture in --out.
    #[arg(long)]
    pub overwrite: bool,
    /// `sim` (the simulated cell) or a robot file (TOML): with a `ros2` or `replay` adapter the
    /// views are captured from that robot and --scene, --seed and --noise do not apply.
    #[arg(long, default_value = "sim")]
    pub robot: String,
}

fn report_skipped(run: &CaptureRun) {
    for i in &run.unreachable {
        eprintln!("view {i}: unreachable, skipped");
    }
    for (i, why) in &run.refused {
        eprintln!("view {i}: refused by the safety layer ({why}), skipped");
    }
}

/// Runs `ssgrasp scene`.
pub fn run(a: &SceneArgs) -> anyhow::Result<()> {
    if a.views == 0 {
        anyhow::bail!("--views must be at least 1");
    }
    let robot = RobotConfig::from_arg(&a.robot)?;
    let final_dir = a.out.clone();
    check_out(&final_dir, &SCENE, a.overwrite, &[])?;
    let _lock = OutLock::acquire(&final_dir, "scene")?;
    if robot.adapter != AdapterKind::Sim {
        return run_robot(a, &robot, &final_dir);
    }
    let t_load = std::time::Instant::now();
    let (spec, lib) = load_scene(&a.scene)?;
    let grip = crate::settings::Settings::default().exec.grip_force;
    let n = super::warn_ungraspable(&lib, grip, &robot.model()?);
    eprintln!(
        "library: {n} objects loaded in {:.2} s",
        t_load.elapsed().as_secs_f64()
    );
    let seed = a.seed.unwrap_or(spec.seed);
    let mut config = robot.sim_config()?;
    config.seed = seed;
    if a.noise {
        config.noise = crate::camera::noise::NoiseModel::d435();
    }
    let t0 = std::time::Instant::now();
    let mut cell = Cell::build(spec, &lib, seed, PhysicsParams::default(), config)?;
    robot.prepare_sim(cell.sim_mut())?;
    // The simulated robot runs behind the same safety layer as a real one, with this file's
    // limits (the hand-eye override applied first, so the layer's model has it too).
    let mut cell = cell.with_safety(&robot.safety)?;
    for (id, name) in &cell.report.fell_off {
        eprintln!(
            "warning: object {id} ({name}) fell off the table while settling and was removed"
        );
    }
    eprintln!(
        "scene {} seed {seed}: {} objects settled in {:.2} s simulated ({:.3} s wall)",
        cell.spec.name,
        cell.sim().object_ids().len(),
        cell.report.settle_seconds,
        t0.elapsed().as_secs_f64()
    );

    // Write into a temporary sibling directory, then rename: a failed run leaves nothing half-written.
    let tmp = partial_dir(&final_dir, "meshes")?;
    let mut rec = match &a.rerun {
        Some(p) => Recorder::to_file(p)?,
        None => Recorder::disabled(),
    };
    let result = capture_scene(a, &robot.view_sphere(), &mut cell, &tmp, &mut rec, seed);
    let (frames, skipped) = match result {
        Ok(v) => v,
        Err(e) => {
            discard_partial(&tmp);
            return Err(e);
        }
    };
    rec.finish()?;
    move_into_place(&tmp, &final_dir, &SCENE)?;
    eprintln!(
        "wrote {} frames to {} ({} of {} planned views unreachable or refused, skipped){}",
        frames,
        final_dir.display(),
        skipped,
        a.views,
        a.rerun
            .as_ref()
            .map(|p| format!("; recording {}", p.display()))
            .unwrap_or_default()
    );
    Ok(())
}

/// What `scene` writes into its output folder.
pub const SCENE: Owned = Owned {
    marker: "camera.json",
    what: "a capture",
    entries: &["camera.json", "depth_*.png", "truth.json", "meshes"],
};

/// `ssgrasp scene --robot FILE.toml` with a live or replayed adapter: the views captured through
/// the trait behind the safety layer; captures and camera.json only (no truth, no meshes).
fn run_robot(a: &SceneArgs, config: &RobotConfig, final_dir: &Path) -> anyhow::Result<()> {
    if a.noise || a.seed.is_some() || a.rerun.is_some() {
        eprintln!("warning: --noise, --seed and --rerun apply to the simulated cell only; ignored");
    }
    let mut robot = config.open(None)?;
    let model = robot.model().clone();
    let views = config.view_sphere().views(a.views);
    let tmp = partial_dir(final_dir, "meshes")?;
    let mut records = vec![];
    let result = (|| -> anyhow::Result<CaptureRun> {
        let mut on_frame = |_: &mut _, frame: &DepthFrame| -> crate::Result<()> {
            let file = format!("depth_{:03}.png", records.len());
            write_depth_png(&tmp.join(&file), frame)?;
            records.push(FrameRecord::new(&file, frame));
            Ok(())
        };
        let run = capture_views(&mut robot, &model, &views, &mut on_frame)?;
        report_skipped(&run);
        if run.frames.is_empty() {
            anyhow::bail!("none of the {} planned views was reachable", views.len());
        }
        Ok(run)
    })();
    let run = match result {
        Ok(run) => run,
        Err(e) => {
            let _ = robot.stop();
            discard_partial(&tmp);
            return Err(e);
        }
    };
    let cam = CameraFile::new(&run.frames[0].intrinsics, records);
    if let Err(e) = cam.write(&tmp.join("camera.json")) {
        discard_partial(&tmp);
        return Err(e.into());
    }
    let _ = std::fs::remove_dir(tmp.join("meshes"));
    move_into_place(&tmp, final_dir, &SCENE)?;
    let stats = robot.stats();
    eprintln!(
        "wrote {} frames to {} from {} ({} unreachable, {} refused by the safety layer; {} \
         commands passed, {} refused)",
        run.frames.len(),
        final_dir.display(),
        a.robot,
        run.unreachable.len(),
        run.refused.len(),
        stats.passed,
        stats.refused
    );
    Ok(())
}

fn capture_scene(
    a: &SceneArgs,
    sphere: &ViewSphere,
    cell: &mut Cell,
    dir: &Path,
    rec: &mut Recorder,
    seed: u64,
) -> anyhow::Result<(usize, usize)> {
    let robot = cell.sim();
    rec.set_time(robot.time());
    log_cell(rec, robot, &cell.placed)?;
    // Truth and meshes first (object poses after settling; the arm does not touch them).
    let mut objects = vec![];
    for (id, pose) in robot.object_poses() {
        let p = cell
            .placed
            .iter()
            .find(|p| p.id == id)
            .expect("placed object");
        let mesh = format!("meshes/{id:02}_{}.obj", p.name());
        p.object.shape.mesh().write_obj(&dir.join(&mesh))?;
        objects.push(ObjectRecord {
            id,
            name: p.name().to_string(),
            category: format!("{:?}", p.object.category()).to_lowercase(),
            split: format!("{:?}", p.object.split()).to_lowercase(),
            pose,
            mesh,
        });
    }
    let views = sphere.views(a.views);
    let model = robot.model.clone();
    let safe = &mut cell.robot;
    let mut records = vec![];
    let mut on_frame = |robot: &mut _, frame: &DepthFrame| -> crate::Result<()> {
        let file = format!("depth_{:03}.png", records.len());
        write_depth_png(&dir.join(&file), frame)?;
        records.push(FrameRecord::new(&file, frame));
        rec.set_time(frame.timestamp);
        let robot: &crate::hardware::safety::Safe<SimRobot> = robot;
        log_poses(rec, robot.inner())?;
        log_frame(rec, frame)
    };
    let run = capture_views(safe, &model, &views, &mut on_frame)?;
    report_skipped(&run);
    let unreachable = run.unreachable.len() + run.refused.len();
    let frames = run.frames;
    if frames.is_empty() {
        anyhow::bail!("none of the {} planned views was reachable", views.len());
    }
    CameraFile::new(&frames[0].intrinsics, records).write(&dir.join("camera.json"))?;
    let t = &cell.spec.table;
    let truth = TruthFile {
        scene: cell.spec.name.clone(),
        seed,
        table: TableRecord {
            center: t.center,
            size: t.size,
            thickness: t.thickness,
            top_z: t.top_z,
        },
        objects,
        fell_off: cell
            .report
            .fell_off
            .iter()
            .map(|(id, n)| FellOff {
                id: *id,
                name: n.clone(),
            })
            .collect(),
        views_planned: views.len(),
        views_unreachable: unreachable,
    };
    truth.write(&dir.join(TRUTH_JSON))?;
    Ok((frames.len(), unreachable))
}

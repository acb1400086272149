//! `ssgrasp reconstruct`: fuse a capture directory (what `ssgrasp scene` or a real arm wrote)
//! into a complete cloud, segment table and objects, report acc_Match and, for simulated
//! captures with a `truth.json`, accuracy and completeness against the true surfaces.

use crate::camera::Captures;
use crate::outputs::{check_out, discard_partial, move_into_place, partial_dir, OutLock, Owned};
use crate::recon::pipeline::{reconstruct, ReconstructConfig, Reconstruction};
use crate::recon::ply::{write_cloud, write_mesh};
use crate::recon::truth::{check, TruthCheckConfig, TruthReport, TruthScene};
use crate::recon::AccMatch;
use crate::viz::Recorder;
use anyhow::Context;
use clap::Args;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `ssgrasp reconstruct`.
#[derive(Debug, Args)]
pub struct ReconstructArgs {
    /// Capture directory (camera.json + depth PNGs; truth.json for the simulation-only check).
    #[arg(long)]
    pub captures: PathBuf,
    /// Output directory for complete.ply, objects/NN.ply and report.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Write a rerun recording (frames, fused surface, clusters) to this .rrd file.
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// Settings file (TOML, the fields of ReconstructConfig); the flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Voxel edge length in metres.
    #[arg(long)]
    pub voxel: Option<f32>,
    /// Truncation distance in voxels.
    #[arg(long)]
    pub trunc_voxels: Option<f32>,
    /// Minimum corner of the volume, x,y,z in metres (world frame).
    #[arg(long, value_delimiter = ',', num_args = 3)]
    pub origin: Option<Vec<f32>>,
    /// Extent of the volume, x,y,z in metres.
    #[arg(long, value_delimiter = ',', num_args = 3)]
    pub size: Option<Vec<f32>>,
    /// acc_Match radii in metres, comma separated.
    #[arg(long, value_delimiter = ',')]
    pub radii: Option<Vec<f32>>,
    /// Threads for fusion and matching.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also write the surface as a triangle mesh (mesh.ply).
    #[arg(long)]
    pub mesh: bool,
    /// Skip the truth check even if truth.json is present.
    #[arg(long)]
    pub no_truth: bool,
    /// Replace an existing report in --out.
    #[arg(long)]
    pub overwrite: bool,
}

impl ReconstructArgs {
    /// The settings: defaults, then the --config file, then the flags.
    pub fn config(&self) -> anyhow::Result<ReconstructConfig> {
        let mut cfg = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?;
                toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
            }
            None => ReconstructConfig::default(),
        };
        if let Some(v) = self.voxel {
            cfg.tsdf.voxel = v;
        }
        if let Some(v) = self.trunc_voxels {
            cfg.tsdf.trunc_voxels = v;
            cfg.tsdf.behind_voxels = cfg.tsdf.behind_voxels.min(v);
        }
        if let Some(o) = &self.origin {
            cfg.tsdf.origin = [o[0], o[1], o[2]];
        }
        if let Some(s) = &self.size {
            cfg.tsdf.size = [s[0], s[1], s[2]];
        }
        if let Some(r) = &self.radii {
            cfg.radii = r.clone();
        }
        if let Some(t) = self.threads {
            cfg.tsdf.threads = t;
        }
        cfg.mesh |= self.mesh;
        cfg.validate()
            .map_err(|m| anyhow::anyhow!("invalid settings: {m}"))?;
        Ok(cfg)
    }
}

/// What `reconstruct` writes into its output folder.
pub const RECONSTRUCTION: Owned = Owned {
    marker: "report.json",
    what: "a reconstruction",
    entries: &["report.json", "complete.ply", "mesh.ply", "objects"],
};

/// Runs `ssgrasp reconstruct`.
pub fn run(a: &ReconstructArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let cfg = a.config()?;
    check_out(&a.out, &RECONSTRUCTION, a.overwrite, &[&a.captures])?;
    let _lock = OutLock::acquire(&a.out, "reconstruct")?;
    let caps = Captures::load(&a.captures)?;
    if caps.frames.is_empty() {
        anyhow::bail!(
            "{}: camera.json lists no frames",
            a.captures.join("camera.json").display()
        );
    }
    let truth = if a.no_truth {
        None
    } else {
        TruthScene::load(&a.captures)?
    };
    let load_s = t0.elapsed().as_secs_f64();
    let rec = match &a.rerun {
        Some(p) => Recorder::to_file(p)?,
        None => Recorder::disabled(),
    };
    let r = reconstruct(&caps.frames, &cfg, &rec)?;
    let t_truth = Instant::now();
    let truth_report = match &truth {
        Some(t) => Some(check(
            t,
            &r.complete.points,
            &r.segmentation.objects,
            &caps.frames,
            &r.volume,
            &TruthCheckConfig {
                threads: cfg.tsdf.threads,
                ..Default::default()
            },
        )?),
        None => None,
    };
    let truth_s = t_truth.elapsed().as_secs_f64();

    let tmp = partial_dir(&a.out, "objects")?;
    let written = write_outputs(&tmp, &r);
    if let Err(e) = written {
        discard_partial(&tmp);
        return Err(e);
    }
    let seconds = t0.elapsed().as_secs_f64();
    let report = report_json(
        &a.captures,
        &caps,
        &cfg,
        &r,
        truth_report.as_ref(),
        load_s,
        truth_s,
        seconds,
    );
    let text = serde_json::to_string_pretty(&report)?;
    if let Err(e) = crate::error::write_atomic(&tmp.join("report.json"), text.as_bytes()) {
        discard_partial(&tmp);
        return Err(e.into());
    }
    rec.finish()?;
    move_into_place(&tmp, &a.out, &RECONSTRUCTION)?;
    print_summary(&a.out, &caps, &r, truth_report.as_ref(), seconds);
    Ok(())
}

fn write_outputs(dir: &Path, r: &Reconstruction) -> anyhow::Result<()> {
    write_cloud(
        &dir.join("complete.ply"),
        &r.complete,
        "ssgrasp complete cloud (TSDF zero crossings, world frame)",
    )?;
    for (k, o) in r.objects.iter().enumerate() {
        write_cloud(
            &dir.join(format!("objects/{k:02}.ply")),
            o,
            &format!("ssgrasp object cluster {k:02} (world frame)"),
        )?;
    }
    if let Some(m) = &r.mesh {
        write_mesh(
            &dir.join("mesh.ply"),
            m,
            "ssgrasp TSDF surface (surface nets, world frame)",
        )?;
    }
    Ok(())
}

/// `{ "0.001": value, … }` for an acc_Match count (null where undefined).
pub fn acc_json(a: &AccMatch) -> Value {
    let mut m = Map::new();
    for (r, v) in a.radii.iter().zip(a.values()) {
        m.insert(format!("{r}"), v.map_or(Value::Null, |v| json!(v)));
    }
    Value::Object(m)
}

#[allow(clippy::too_many_arguments)]
fn report_json(
    dir: &Path,
    caps: &Captures,
    cfg: &ReconstructConfig,
    r: &Reconstruction,
    truth: Option<&TruthReport>,
    load_s: f64,
    truth_s: f64,
    seconds: f64,
) -> Value {
    let skipped: Vec<usize> = r
        .frame_stats
        .iter()
        .enumerate()
        .filter(|(_, s)| s.pixels_in_volume == 0)
        .map(|(i, _)| i)
        .collect();
    let plane = &r.segmentation.plane;
    let objects: Vec<Value> = r
        .objects
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let c = o
                .points
                .iter()
                .fold(crate::math::Vec3::zeros(), |s, p| s + p.coords)
                / o.len().max(1) as f32;
            let (lo, hi) = o.bounds().unwrap_or_default();
            json!({
                "index": k,
                "file": format!("objects/{k:02}.ply"),
                "points": o.len(),
                "centroid": [c.x, c.y, c.z],
                "bounds": [[lo.x, lo.y, lo.z], [hi.x, hi.y, hi.z]],
                "acc_match": acc_json(&r.acc.per_object[k]),
                "single_view_points": r.acc.per_object[k].total,
                "truth": truth.map(|t| json!(t.clusters[k])),
            })
        })
        .collect();
    json!({
        "captures": dir.display().to_string(),
        "frames": caps.frames.len(),
        "frames_used": r.frames_used,
        "frames_skipped": skipped,
        "voxel_m": cfg.tsdf.voxel,
        "trunc_m": cfg.tsdf.trunc(),
        "volume": {
            "min": r.volume.min.coords.as_slice(),
            "max": r.volume.max.coords.as_slice(),
            "dims": cfg.tsdf.dims(),
        },
        "points": r.complete.len(),
        "table_plane": {
            "normal": plane.normal.as_slice(),
            "offset": plane.offset,
            "points": r.segmentation.table.len(),
        },
        "noise_points": r.segmentation.noise,
        "acc_match": acc_json(&r.acc.objects),
        "acc_match_points": r.acc.objects.total,
        "acc_match_scene": acc_json(&r.acc.scene),
        "acc_match_per_frame": r.acc.per_frame.iter().map(acc_json).collect::<Vec<_>>(),
        "objects": objects,
        "accuracy_m": truth.and_then(|t| t.accuracy_m).map(|s| json!({"median": s.median, "p95": s.p95, "mean": s.mean, "max": s.max, "points": s.count})),
        "accuracy_objects_m": truth.and_then(|t| t.accuracy_objects_m).map(|s| json!({"median": s.median, "p95": s.p95, "mean": s.mean, "max": s.max, "points": s.count})),
        "completeness": truth.and_then(|t| t.completeness),
        "completeness_radius_m": truth.map(|t| t.completeness_radius_m),
        "truth_objects": truth.map(|t| json!(t.objects)),
        "seconds": seconds,
        "timings_s": {
            "load": load_s,
            "integrate": r.timings.integrate,
            "extract": r.timings.extract,
            "segment": r.timings.segment,
            "acc_match": r.timings.acc_match,
            "truth": truth_s,
        },
        "config": cfg,
    })
}

fn print_summary(
    out: &Path,
    caps: &Captures,
    r: &Reconstruction,
    truth: Option<&TruthReport>,
    seconds: f64,
) {
    let at = |a: &AccMatch, r: f32| {
        a.radii
            .iter()
            .position(|x| (x - r).abs() < 1e-7)
            .and_then(|i| a.value(i))
    };
    eprintln!(
        "fused {} of {} frames: {} points, {} objects; acc_Match(2 mm) = {}",
        r.frames_used,
        caps.frames.len(),
        r.complete.len(),
        r.objects.len(),
        at(&r.acc.objects, 0.002).map_or("n/a".into(), |v| format!("{v:.4}"))
    );
    if let Some(t) = truth {
        if let Some(s) = t.accuracy_m {
            eprintln!(
                "truth: accuracy median {:.2} mm, p95 {:.2} mm; completeness ({} mm) {}",
                s.median * 1e3,
                s.p95 * 1e3,
                t.completeness_radius_m * 1e3,
                t.completeness
                    .map_or("n/a".into(), |c| format!("{:.1} %", c * 100.0))
            );
        }
    }
    eprintln!("wrote {} in {seconds:.2} s", out.display());
}

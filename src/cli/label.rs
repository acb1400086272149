//! `ssgrasp label`: sample grasps on a reconstruction, label them by force closure, crop the
//! kept ones from the single views and write dataset shards (+ the label agreement with the
//! true geometry when the captures come from the simulator).

use crate::camera::Captures;
use crate::dataset::build::{add_scene, SceneOutcome, SceneSource};
use crate::dataset::{DatasetWriter, Manifest, Split, MANIFEST};
use crate::grasp::cloud::{estimate_table_z, Cloud};
use crate::grasp::pipeline::LabelConfig;
use crate::grasp::quality::{truth_cloud, PlacedTruth};
use crate::grasp::views::{merge_views, view_cloud};
use crate::math::{Pt3, Vec3};
use crate::object::ObjectLibrary;
use crate::outputs::{add_into_place, discard_partial, partial_dir, OutLock};
use crate::recon::TruthFile;
use crate::sim::cell::BUILTIN_LIBRARY;
use crate::viz::{paths, score_colour, Recorder};
use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `ssgrasp label`.
#[derive(Debug, Args)]
pub struct LabelArgs {
    /// Reconstruction directory (`complete.ply` with normals, optional `objects/*.ply`);
    /// repeat together with --captures for several scenes.
    #[arg(long, required = true)]
    pub recon: Vec<PathBuf>,
    /// Capture directory of the same scene (`camera.json` + depth PNGs; `truth.json` in
    /// simulation); one per --recon.
    #[arg(long, required = true)]
    pub captures: Vec<PathBuf>,
    /// Dataset directory to write (must not hold a dataset unless --append).
    #[arg(long)]
    pub out: PathBuf,
    /// Grasps kept per scene, half good and half bad.
    #[arg(long, default_value_t = 200)]
    pub grasps: usize,
    /// Seed of the sampling, balancing and crops.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write a rerun recording: candidates coloured by score, kept grasps and crops.
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// Add the scenes to the existing dataset in --out.
    #[arg(long)]
    pub append: bool,
    /// Train/test assignment of the scenes (auto: by scene id and --test-fraction).
    #[arg(long, value_enum, default_value_t = SplitArg::Auto)]
    pub split: SplitArg,
    /// Fraction of scenes held out for testing (new datasets only).
    #[arg(long, default_value_t = 0.2)]
    pub test_fraction: f32,
    /// Table top height (m); default: estimated from the complete cloud.
    #[arg(long)]
    pub table_z: Option<f32>,
    /// Surface points sampled at most per scene.
    #[arg(long)]
    pub max_samples: Option<usize>,
    /// Single views cropped per grasp at most.
    #[arg(long)]
    pub max_views: Option<usize>,
    /// Fewest single-view points in a closing region (fewer: the pair is skipped).
    #[arg(long)]
    pub min_points: Option<usize>,
    /// Samples per shard (new datasets only).
    #[arg(long, default_value_t = 1000)]
    pub shard_size: usize,
    /// Store crop normals (`normals` [N,1024,3]) too (new datasets only).
    #[arg(long)]
    pub normals: bool,
    /// Label settings (JSON, `LabelConfig`: gripper, ladder, thresholds, contact, candidates,
    /// crop, …); the flags above override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Object library for the true geometry (default: the built-in one).
    #[arg(long)]
    pub library: Option<PathBuf>,
    /// Skip the label-agreement check even where `truth.json` exists.
    #[arg(long)]
    pub no_truth: bool,
    /// Without a reconstruction: merge the captures' views into a stand-in complete cloud
    /// (2 mm voxels, image normals) instead of reading --recon (which is then only a name).
    #[arg(long)]
    pub merge_views: bool,
}

/// `--split` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    /// By scene id: every 1/test-fraction-th scene is a test scene.
    Auto,
    /// All scenes of this run are training scenes.
    Train,
    /// All scenes of this run are test scenes.
    Test,
}

/// Runs `ssgrasp label`.
pub fn run(a: &LabelArgs) -> anyhow::Result<()> {
    if a.recon.len() != a.captures.len() {
        bail!(
            "{} --recon but {} --captures: give one capture directory per reconstruction",
            a.recon.len(),
            a.captures.len()
        );
    }
    let mut cfg = match &a.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            crate::json::from_str::<LabelConfig>(&text, p)?
        }
        None => LabelConfig::default(),
    };
    cfg.grasps = a.grasps;
    if let Some(v) = a.max_samples {
        cfg.max_samples = v;
    }
    if let Some(v) = a.max_views {
        cfg.max_views = v;
    }
    if let Some(v) = a.min_points {
        cfg.crop.min_points = v;
    }
    cfg.validate()?;
    if !(0.0..=1.0).contains(&a.test_fraction) {
        bail!("--test-fraction {} must lie in 0..1", a.test_fraction);
    }
    // Check the inputs before anything is written.
    for (recon, captures) in a.recon.iter().zip(&a.captures) {
        let cam = captures.join(crate::camera::capture_io::CAMERA_JSON);
        if !cam.exists() {
            bail!("{}: no such file (not a capture directory)", cam.display());
        }
        let ply = recon.join("complete.ply");
        if !a.merge_views && !ply.exists() {
            bail!(
                "{}: no such file (run `ssgrasp reconstruct` first, or pass --merge-views to label \
                 a stand-in cloud merged from the captures)",
                ply.display()
            );
        }
    }
    crate::outputs::check_not_input(
        &a.out,
        &a.recon
            .iter()
            .chain(&a.captures)
            .map(PathBuf::as_path)
            .collect::<Vec<_>>(),
    )?;
    let _lock = OutLock::acquire(&a.out, "label")?;
    let manifest = if a.append {
        let m = Manifest::load(&a.out)?;
        if m.points_per_sample != cfg.crop.points {
            bail!(
                "{}: the dataset holds {}-point crops, the settings make {}",
                a.out.display(),
                m.points_per_sample,
                cfg.crop.points
            );
        }
        None
    } else {
        if a.out.join(MANIFEST).exists() {
            bail!(
                "{} already holds a dataset ({MANIFEST}); pass --append to add to it or choose \
                 another directory",
                a.out.display()
            );
        }
        Some(Manifest::new(
            a.seed,
            a.test_fraction,
            cfg.crop.points,
            a.normals,
            a.shard_size,
            serde_json::to_value(&cfg)?,
        ))
    };
    let library = match &a.library {
        Some(p) => ObjectLibrary::load(p)?,
        None => ObjectLibrary::from_toml_str(BUILTIN_LIBRARY, "scenes/objects.toml")?,
    };
    let rec = match &a.rerun {
        Some(p) => Recorder::to_file(p)?,
        None => Recorder::disabled(),
    };
    let force = match a.split {
        SplitArg::Auto => None,
        SplitArg::Train => Some(Split::Train),
        SplitArg::Test => Some(Split::Test),
    };
    // Everything is written into a partial folder beside --out and moved in (the manifest
    // last) only when every scene is labelled: a failing run leaves --out as it was.
    let tmp = partial_dir(&a.out, "")?;
    let labelled = (|| -> anyhow::Result<Manifest> {
        let mut writer = match manifest {
            Some(m) => DatasetWriter::create(&tmp, m)?,
            None => DatasetWriter::continue_in(&a.out, &tmp)?,
        };
        for (recon, captures) in a.recon.iter().zip(&a.captures) {
            label_one(a, &cfg, &mut writer, &library, &rec, recon, captures, force)?;
        }
        Ok(writer.finish()?)
    })();
    let m = match labelled {
        Ok(m) => m,
        Err(e) => {
            discard_partial(&tmp);
            return Err(e);
        }
    };
    add_into_place(&tmp, &a.out, MANIFEST)?;
    rec.finish()?;
    let test_scenes = m
        .scenes
        .iter()
        .filter(|s| s.split == Some(Split::Test))
        .count();
    eprintln!(
        "dataset {}: {} scenes ({} test), {} shards; train {} good / {} bad, test {} good / {} bad",
        a.out.display(),
        m.scenes.len(),
        test_scenes,
        m.shards.len(),
        m.counts.train.good,
        m.counts.train.bad,
        m.counts.test.good,
        m.counts.test.bad
    );
    if test_scenes == 0 && force.is_none() {
        eprintln!(
            "note: no test scene yet (with --test-fraction {} scene ids {} … are test scenes); \
             append more scenes or pass --split test",
            m.test_fraction,
            (1.0 / m.test_fraction.max(1e-6)).ceil() as u64 - 1
        );
    }
    Ok(())
}

/// The complete cloud and the seeds of a reconstruction directory.
/// Points and their normals.
type Surface = (Vec<Pt3>, Vec<Vec3>);

fn load_recon(dir: &Path) -> anyhow::Result<(Surface, Option<Surface>)> {
    let path = dir.join("complete.ply");
    let c = crate::recon::ply::read_cloud(&path)?;
    if !c.has_normals() {
        bail!(
            "{}: the complete cloud has no normals (nx ny nz); labelling needs them",
            path.display()
        );
    }
    let objects = dir.join("objects");
    let seeds = if objects.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(&objects)
            .with_context(|| format!("listing {}", objects.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "ply"))
            .collect();
        files.sort();
        let (mut p, mut n) = (Vec::new(), Vec::new());
        for f in &files {
            let o = crate::recon::ply::read_cloud(f)?;
            if o.has_normals() {
                p.extend(o.points);
                n.extend(o.normals);
            }
        }
        (!p.is_empty()).then_some((p, n))
    } else {
        None
    };
    Ok(((c.points, c.normals), seeds))
}

#[allow(clippy::too_many_arguments)]
fn label_one(
    a: &LabelArgs,
    cfg: &LabelConfig,
    writer: &mut DatasetWriter,
    library: &ObjectLibrary,
    rec: &Recorder,
    recon: &Path,
    captures: &Path,
    force: Option<Split>,
) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let caps = Captures::load(captures)?;
    if caps.frames.is_empty() {
        bail!("{}: no frames", captures.display());
    }
    let ((points, normals), seeds) = if a.merge_views {
        (merge_views(&caps.frames, 0.002), None)
    } else {
        load_recon(recon)?
    };
    let complete = Cloud::new(&points, &normals)?;
    let table_z = a.table_z.or_else(|| estimate_table_z(&points, &normals));
    let store_normals = writer.manifest().normals;
    let views = caps
        .frames
        .iter()
        .map(|f| view_cloud(f, store_normals))
        .collect::<crate::Result<Vec<_>>>()?;
    let truth = if a.no_truth {
        None
    } else {
        TruthFile::load(captures)?
            .map(|f| truth_cloud(&PlacedTruth::from_file(&f), library, 0.0015, a.seed))
            .transpose()?
    };
    let load_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (sp, sn) = match &seeds {
        Some((p, n)) => (p.as_slice(), n.as_slice()),
        None => (points.as_slice(), normals.as_slice()),
    };
    let src = SceneSource {
        complete: &complete,
        seeds: (sp, sn),
        table_z,
        views: &views,
        truth: truth.as_ref(),
        recon: &recon.display().to_string(),
        captures: &captures.display().to_string(),
    };
    let out = add_scene(writer, &src, cfg, a.seed, force)?;
    let e = &out.entry;
    eprintln!(
        "scene {} ({}): {} points, table z {}, {} views; {} surface points → {} candidates: \
         {} good, {} bad ({} not closed at μ {}), {} between; kept {} + {}; {} samples, {} pairs \
         skipped; {:.2} s (+{:.2} s loading)",
        e.id,
        e.split.map_or("?", |s| s.name()),
        complete.len(),
        table_z.map_or("unknown".into(), |z| format!("{z:.4}")),
        views.len(),
        e.sampling.samples,
        e.sampling.candidates,
        e.labelled.good,
        e.labelled.bad,
        e.labelled.not_closed,
        cfg.ladder.max(),
        e.labelled.between,
        e.kept.good,
        e.kept.bad,
        e.samples.total(),
        e.skipped_pairs,
        t1.elapsed().as_secs_f64(),
        load_s,
    );
    if let Some(ag) = &out.agreement {
        eprintln!(
            "  label agreement with the true geometry: {:.1} % of {} candidates labelled by both \
             ({} kept grasps: {:.1} %)",
            100.0 * ag.rate,
            ag.both_labelled,
            ag.kept,
            100.0 * ag.kept_rate
        );
    }
    if e.kept.good < (cfg.grasps / 2) as u64 {
        eprintln!(
            "  warning: only {} good and {} bad grasps found for {} wanted (raise --max-samples)",
            e.labelled.good, e.labelled.bad, cfg.grasps
        );
    }
    log_scene(rec, cfg, &complete, &views, &out)?;
    Ok(())
}

/// Figures 4 and 6 of the paper: the cloud, candidates coloured by score (green good, red bad,
/// yellow between; one entity per class, at most 100 each), and on the `crop` timeline one
/// kept grasp after another with its closing region (light yellow) and crop (purple).
fn log_scene(
    rec: &Recorder,
    cfg: &LabelConfig,
    complete: &Cloud,
    views: &[Cloud],
    out: &SceneOutcome,
) -> anyhow::Result<()> {
    use crate::grasp::closure::Label;
    if !rec.is_enabled() {
        return Ok(());
    }
    rec.set_step("scene", out.entry.id as i64);
    rec.set_step("crop", 0);
    let pts = crate::viz::pts(complete.points());
    rec.points(paths::CLOUD, &pts, &[[170, 170, 170, 255]], 0.001)?;
    let th = cfg.thresholds;
    let colour = |mu: Option<f32>| {
        score_colour(match mu {
            None => 0.0,
            Some(m) => ((th.bad - m) / (th.bad - th.good)).clamp(0.0, 1.0),
        })
    };
    let g = &out.labels.grasps;
    let width = cfg.gripper.max_opening;
    for (label, name) in [
        (Label::Good, "good"),
        (Label::Bad, "bad"),
        (Label::Between, "between"),
    ] {
        let all: Vec<_> = g.iter().filter(|x| x.quality.label == label).collect();
        let step = all.len().div_ceil(100).max(1);
        let shown: Vec<_> = all.into_iter().step_by(step).collect();
        let poses: Vec<_> = shown.iter().map(|x| x.candidate.pose).collect();
        let colours: Vec<_> = shown.iter().map(|x| colour(x.quality.score)).collect();
        rec.grasps(
            &format!("{}/{name}", paths::CANDIDATES),
            &poses,
            &vec![width; poses.len()],
            &cfg.gripper,
            &colours,
        )?;
    }
    // Crops: the first view of up to 12 kept grasps, alternating good and bad.
    let region = crate::grasp::crop::crop_region(&cfg.gripper);
    let mut firsts: Vec<(usize, usize)> = Vec::new();
    for &(gi, v) in &out.pairs {
        if firsts.last().is_none_or(|l| l.0 != gi) {
            firsts.push((gi, v));
        }
    }
    let (good, bad): (Vec<_>, Vec<_>) = firsts
        .into_iter()
        .partition(|(gi, _)| g[*gi].quality.label == Label::Good);
    let picks = good.iter().zip(&bad).flat_map(|(a, b)| [*a, *b]).take(12);
    let path = format!("{}/crop", paths::GRASPS);
    for (k, (gi, v)) in picks.enumerate() {
        rec.set_step("crop", k as i64);
        let x = &g[gi];
        let pose = x.candidate.pose;
        let idx = views[v].indices_in_box(&pose, &region);
        let world: Vec<[f32; 3]> = idx
            .iter()
            .map(|&i| crate::viz::pt(&views[v].points()[i]))
            .collect();
        rec.points(
            &format!("{path}/points"),
            &world,
            &[[150, 60, 200, 255]],
            0.0015,
        )?;
        let mu = x
            .quality
            .score
            .map_or("not closed".into(), |m| format!("μ {m:.1}"));
        rec.boxes(
            &format!("{path}/region"),
            &[crate::viz::pt(&(pose * region.center()))],
            &[crate::viz::vec(&region.half_extents())],
            Some(&[pose.rotation]),
            &[[255, 240, 150, 90]],
            &[&format!("view {v}: {mu}, {} points", idx.len())],
        )?;
        rec.grasp(
            &format!("{path}/hand"),
            &pose,
            width,
            &cfg.gripper,
            colour(x.quality.score),
        )?;
    }
    Ok(())
}

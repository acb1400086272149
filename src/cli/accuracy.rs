//! `ssgrasp accuracy`: acc_Match (the paper's eq. 4) of a single-view cloud against a complete
//! cloud, both PLY files in the same frame.

use crate::recon::ply::read_cloud;
use crate::recon::{acc_match, CloudIndex};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `ssgrasp accuracy`.
#[derive(Debug, Args)]
pub struct AccuracyArgs {
    /// Single-view cloud (PLY).
    #[arg(long)]
    pub single: PathBuf,
    /// Complete cloud (PLY), in the same frame.
    #[arg(long)]
    pub complete: PathBuf,
    /// Search radius in metres; several may be given, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0.002")]
    pub radius: Vec<f32>,
    /// Threads for the queries.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Print JSON (`{"points": N, "acc_match": {"0.002": v}}`) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `ssgrasp accuracy`.
pub fn run(a: &AccuracyArgs) -> anyhow::Result<()> {
    if let Some(r) = a.radius.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        anyhow::bail!("--radius {r} must be a positive length in metres");
    }
    if a.radius.iter().any(|&r| r > 1.0) {
        eprintln!("warning: a radius above 1 m; radii are in metres (2 mm = 0.002)");
    }
    let single = read_cloud(&a.single)?;
    let complete = read_cloud(&a.complete)?;
    if single.is_empty() {
        anyhow::bail!(
            "{}: the single-view cloud has no points",
            a.single.display()
        );
    }
    if complete.is_empty() {
        anyhow::bail!("{}: the complete cloud has no points", a.complete.display());
    }
    let index = CloudIndex::new(&complete.points)?;
    let acc = acc_match(&single.points, &index, &a.radius, a.threads.max(1));
    if a.json {
        let v = serde_json::json!({
            "points": acc.total,
            "complete_points": complete.len(),
            "acc_match": super::reconstruct::acc_json(&acc),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        for (i, r) in acc.radii.iter().enumerate() {
            println!(
                "acc_Match(r = {r} m) = {:.6}  ({} of {} single-view points matched)",
                acc.value(i).unwrap_or(0.0),
                acc.matched[i],
                acc.total
            );
        }
    }
    Ok(())
}

//! Output folders written whole: a partial folder beside the final one, renamed into place
//! when complete.

use anyhow::Context;
use std::path::{Path, PathBuf};

/// A fresh partial folder beside `final_dir` (`.NAME.partial-PID`) with the subfolder `sub`.
pub fn partial_dir(final_dir: &Path, sub: &str) -> anyhow::Result<PathBuf> {
    let parent = final_dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    let name = final_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(tmp.join(sub))
        .with_context(|| format!("creating {}", tmp.display()))?;
    Ok(tmp)
}

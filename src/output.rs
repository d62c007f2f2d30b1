//! Writing outputs so that nothing is ever half-written: each file goes to a
//! temporary file in its own directory and is renamed into place when whole.

use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The progress bar of a long search on stderr: `len` rollouts.
pub fn rollout_bar(len: usize) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(len as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} rollouts ({per_sec}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// Fails early, before long work, if `path`'s directory does not exist or is
/// not writable.
pub fn check_writable(path: &Path) -> Result<()> {
    let dir = existing_directory(path)?;
    tempfile::Builder::new()
        .prefix(".quadtune-probe-")
        .tempfile_in(dir)
        .with_context(|| format!("{}: cannot write here", path.display()))?;
    Ok(())
}

/// The directory `path` would be written in, which must exist.
fn existing_directory(path: &Path) -> Result<&Path> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        // An I/O failure (exit 3), as the write itself would have been.
        let missing = std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("no directory {}", dir.display()),
        );
        return Err(
            anyhow::Error::new(missing).context(format!("{}: cannot write", path.display()))
        );
    }
    Ok(dir)
}

/// Writes `path` atomically with `write`, which gets a buffered writer.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let dir = existing_directory(path)?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(".quadtune-").suffix(".tmp");
    // The mode a plain new file gets (0666 less the umask), as cp and editors
    // give: tempfile's 0600 would survive the rename, and other tools and
    // users read these files.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let tmp = builder
        .tempfile_in(dir)
        .with_context(|| format!("{}: cannot write here", path.display()))?;
    let mut out = BufWriter::new(tmp);
    write(&mut out)
        .and_then(|()| out.flush())
        .with_context(|| format!("{}: write failed", path.display()))?;
    let tmp = out
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("{}: write failed", path.display()))?;
    tmp.as_file()
        .sync_all()
        .with_context(|| format!("{}: write failed", path.display()))?;
    tmp.persist(path)
        .map_err(|e| e.error)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: outputs came out 0600, the temporary file's mode.
    #[cfg(unix)]
    #[test]
    fn an_output_gets_the_mode_of_a_plain_new_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain");
        std::fs::write(&plain, "x").unwrap();
        let ours = dir.path().join("ours.json");
        write_atomically(&ours, |w| w.write_all(b"{}")).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), mode(&plain));
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_whole_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.json");
        std::fs::write(&path, "old contents").unwrap();
        let result = write_atomically(&path, |w| {
            w.write_all(b"half of the new")?;
            Err(std::io::Error::other("disk full"))
        });
        let err = format!("{:#}", result.unwrap_err());
        assert!(
            err.contains("g.json: write failed") && err.contains("disk full"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old contents");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["g.json"]);
        write_atomically(&path, |w| w.write_all(b"new contents")).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new contents");
    }
}

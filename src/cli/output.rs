//! Writing output files safely: all or nothing (a temporary file in the same folder, then a rename).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// Writes `bytes` to `path` atomically: the data goes to a hidden temporary file next to `path`,
/// which is renamed over `path` once complete, so a failure never leaves a half-written file.
/// Missing parent folders are created (call this only after every input has been checked).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let parent = parent_of(path);
    std::fs::create_dir_all(&parent).with_context(|| format!("{}: cannot create the folder", parent.display()))?;
    let name = path.file_name().with_context(|| format!("{}: not a file name", path.display()))?;
    let tmp = parent.join(format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        bail!("{}: cannot write: {e}", path.display());
    }
    Ok(())
}

/// An output file being written: a hidden temporary file next to its path, renamed into place by
/// [`commit_all`] once every output is complete. Dropped before that, it removes the temporary
/// file and the folders it created, so a failed command leaves nothing behind.
pub struct Staged {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
    /// The outermost folder this file's creation made (removed again if it is not committed).
    created: Option<PathBuf>,
    committed: bool,
}

impl Staged {
    /// Starts writing `path` (creating missing parent folders).
    pub fn create(path: &Path) -> Result<Staged> {
        let parent = parent_of(path);
        let created = parent.ancestors().take_while(|a| !a.as_os_str().is_empty() && !a.exists()).last().map(Path::to_path_buf);
        std::fs::create_dir_all(&parent).with_context(|| format!("{}: cannot create the folder", parent.display()))?;
        let name = path.file_name().with_context(|| format!("{}: not a file name", path.display()))?;
        let tmp = parent.join(format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id()));
        let mut staged = Staged { path: path.to_path_buf(), tmp, file: None, created, committed: false };
        let file = std::fs::File::create(&staged.tmp).with_context(|| format!("{}: cannot write", path.display()))?;
        staged.file = Some(std::io::BufWriter::new(file));
        Ok(staged)
    }

    /// Appends `bytes` (an error names the file).
    pub fn write(&mut self, bytes: &[u8]) -> permap::Result<()> {
        let file = self.file.as_mut().expect("open until committed");
        file.write_all(bytes).map_err(|e| permap::PermapError::io(&self.path, e))
    }

    /// Flushes and syncs the temporary file.
    fn finish(&mut self) -> Result<()> {
        let file = self.file.take().expect("finished once");
        let file =
            file.into_inner().map_err(|e| e.into_error()).with_context(|| format!("{}: cannot write", self.path.display()))?;
        file.sync_all().with_context(|| format!("{}: cannot write", self.path.display()))
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if self.committed {
            return;
        }
        // Not committed (an error on the way): nothing half-written stays behind.
        self.file = None;
        let _ = std::fs::remove_file(&self.tmp);
        if let Some(top) = &self.created {
            for dir in parent_of(&self.path).ancestors() {
                // Only folders this file made, and only while they are empty.
                if std::fs::remove_dir(dir).is_err() || dir == top.as_path() {
                    break;
                }
            }
        }
    }
}

/// Completes every staged file, then renames them all into place (all or nothing: a failure
/// removes the temporary files).
pub fn commit_all(mut staged: Vec<Staged>) -> Result<()> {
    for s in &mut staged {
        s.finish()?;
    }
    for s in &mut staged {
        std::fs::rename(&s.tmp, &s.path).with_context(|| format!("{}: cannot write", s.path.display()))?;
        s.committed = true;
    }
    Ok(())
}

/// Writes several files all or nothing: each goes to a temporary file first, and only when every
/// one is complete are they renamed into place (a failure removes the temporary files).
pub fn write_all_atomic(files: &[(&Path, &[u8])]) -> Result<()> {
    let mut staged = Vec::with_capacity(files.len());
    for (path, bytes) in files {
        let mut s = Staged::create(path)?;
        s.write(bytes)?;
        staged.push(s);
    }
    commit_all(staged)
}

/// Writes UTF-8 text atomically (see [`write_atomic`]).
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, text.as_bytes())
}

/// The folder a path lives in (`.` for a bare file name).
fn parent_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Checks before any work that `path` can be an output file: not an existing folder, and with an
/// extension among `extensions` (if any are given).
pub fn check_output_file(path: &Path, what: &str, extensions: &[&str]) -> Result<()> {
    if path.is_dir() {
        bail!("{}: is a folder; {what} must be a file path", path.display());
    }
    if !extensions.is_empty() {
        let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        if !extensions.contains(&ext.as_str()) {
            bail!("{}: {what} must end in .{}", path.display(), extensions.join(" or ."));
        }
    }
    Ok(())
}

/// Checks before any work that `dir` can be an output folder: it is a folder or does not exist yet.
pub fn check_output_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!("{}: exists and is not a folder", dir.display());
    }
    Ok(())
}

/// A fresh, empty temporary folder next to `dir` (for outputs that are moved into `dir` when
/// complete).
pub fn staging_dir(dir: &Path) -> Result<PathBuf> {
    let parent = parent_of(dir);
    std::fs::create_dir_all(&parent).with_context(|| format!("{}: cannot create the folder", parent.display()))?;
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let staging = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).with_context(|| format!("{}: cannot clear", staging.display()))?;
    }
    std::fs::create_dir(&staging).with_context(|| format!("{}: cannot create the folder", staging.display()))?;
    Ok(staging)
}

/// Moves every file of `from` into `to` (created if missing), each with one rename.
pub fn move_contents(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("{}: cannot create the folder", to.display()))?;
    let entries = std::fs::read_dir(from).with_context(|| format!("{}: cannot list", from.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("{}: cannot list", from.display()))?;
        let target = to.join(entry.file_name());
        if target.is_dir() {
            bail!("{}: is a folder; cannot replace it with a file", target.display());
        }
        std::fs::rename(entry.path(), &target).with_context(|| format!("{}: cannot write", target.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub").join("a.txt");
        write_text(&p, "one").unwrap();
        write_text(&p, "two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn staged_files_move_into_place() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("results");
        let staging = staging_dir(&out).unwrap();
        std::fs::write(staging.join("a.csv"), "1").unwrap();
        std::fs::write(staging.join("b.png"), "2").unwrap();
        move_contents(&staging, &out).unwrap();
        std::fs::remove_dir_all(&staging).unwrap();
        assert_eq!(std::fs::read_to_string(out.join("a.csv")).unwrap(), "1");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "only the results folder is left");
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
    }

    #[test]
    fn output_checks_reject_folders_and_wrong_extensions() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_output_file(dir.path(), "--out", &["png"]).is_err());
        assert!(check_output_file(&dir.path().join("x.jpg"), "--out", &["png"]).is_err());
        assert!(check_output_file(&dir.path().join("x.PNG"), "--out", &["png"]).is_ok());
    }
}
